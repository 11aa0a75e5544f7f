"""Dependencies of the routes: settings, a store connection per request, the job runner, auth."""

from __future__ import annotations

import asyncio
import hmac
import queue
import sqlite3
import threading
import time
from collections.abc import AsyncIterator, Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import Annotated, Any, TypeVar

import sqlite_utils
from fastapi import Depends, Path, Query, Request
from pydantic import BeforeValidator

from ..jobs import JobRunner
from ..schemas.common import MAX_ID
from ..settings import Settings
from ..store.database import open_database
from ..store.errors import StoreUnavailable, store_fault
from .errors import ApiError

__all__ = [
    "DbDep",
    "PathId",
    "Position",
    "RunnerDep",
    "STREAM_POLL_S",
    "SettingsDep",
    "StoreDep",
    "StoreGate",
    "WriteAuth",
    "last_event_position",
    "pooled_db",
    "require_write_token",
]

STREAM_POLL_S = 0.25  # how often an event stream looks for new rows


def _decimal_id(value: Any) -> Any:
    """A path id as written: digits only, with no leading zero. Pydantic's int would also read
    ``1.0``, ``1 ``, ``+1`` or ``01`` as 1, so ``/tasks/1%20`` or ``/tasks/01`` would reach task 1:
    one resource has one URL (ids start at 1, so no id is ``0`` either; ``Path(ge=1)`` says so)."""
    if isinstance(value, str) and not (value.isascii() and value.isdigit()):
        raise ValueError("expected an id of decimal digits only (no sign, point, exponent or space)")
    if isinstance(value, str) and len(value) > 1 and value.startswith("0"):
        plain = value.lstrip("0")
        hint = f" (write {plain})" if plain and len(plain) <= 20 else ""
        raise ValueError(f"expected an id with no leading zero{hint}")
    return value


# Ids in paths and log positions in queries: bounded like SQLite's 64-bit integers.
PathId = Annotated[int, BeforeValidator(_decimal_id), Path(ge=1, le=MAX_ID)]
Position = Annotated[int, Query(ge=0, le=MAX_ID, description="return events after this position")]


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


class ConnectionPool:
    """Open store connections kept for reuse: one request holds one at a time.

    Opening a connection (and its PRAGMAs) costs about 0.5 ms, a third of a small GET.
    """

    def __init__(self, path, size: int = 32, busy_timeout_s: float = 10.0) -> None:
        self.path, self.size, self.busy_timeout_s = path, size, busy_timeout_s
        self._free: queue.SimpleQueue[sqlite_utils.Database] = queue.SimpleQueue()

    def acquire(self) -> sqlite_utils.Database:
        try:
            return self._free.get_nowait()
        except queue.Empty:
            return open_database(self.path, busy_timeout_s=self.busy_timeout_s)

    def release(self, db: sqlite_utils.Database) -> None:
        if db.conn.in_transaction:  # a request that failed mid-transaction
            db.conn.rollback()
        if self._free.qsize() < self.size:
            self._free.put(db)
        else:
            db.close()

    def close(self) -> None:
        while True:
            try:
                self._free.get_nowait().close()
            except queue.Empty:
                return


T = TypeVar("T")


class StoreGate:
    """Store access off the event loop with a bounded wait: ``await gate.run(fn, ...)`` runs
    ``fn(db, ...)`` on one of ``threads`` store threads with a pooled connection.

    A store that does not answer in ``timeout_s`` (a lock, a frozen or failing disk) gives
    :class:`StoreUnavailable` (503 + Retry-After) while the thread waits on; when every thread has
    been stuck for longer than that, new requests are answered 503 at once instead of queueing
    behind them. Under ordinary load calls queue (at most ``64 × threads``). The event
    loop (``/health``, the streams) never waits for the store.
    """

    def __init__(self, pool: ConnectionPool, threads: int = 8, timeout_s: float = 5.0) -> None:
        self.pool, self.threads, self.timeout_s = pool, threads, timeout_s
        self._executor = ThreadPoolExecutor(threads, thread_name_prefix="thermopt-store")
        self._lock = threading.Lock()
        self._busy = 0  # calls submitted and not finished (running or queued)
        self._started: dict[int, float] = {}  # running calls: thread id -> start (monotonic)
        self.max_queued = 64 * threads

    @property
    def busy(self) -> int:
        """Store threads working or waiting now."""
        with self._lock:
            return self._busy

    def _stuck(self) -> bool:
        """Every store thread busy with a call older than the timeout: the store is not answering."""
        now = time.monotonic()
        return len(self._started) >= self.threads and all(
            now - t > self.timeout_s for t in self._started.values()
        )

    def _call(self, fn: Callable[..., T], args: tuple) -> T:
        me = threading.get_ident()
        with self._lock:
            self._started[me] = time.monotonic()
        try:
            db = self.pool.acquire()
            try:
                return fn(db, *args)
            finally:
                self.pool.release(db)
        except (sqlite3.Error, OSError) as exc:
            fault = store_fault(exc)
            if fault is None:
                raise
            raise fault from exc
        finally:
            with self._lock:
                self._busy -= 1
                self._started.pop(me, None)

    async def run(self, fn: Callable[..., T], *args: Any, timeout_s: float | None = None) -> T:
        with self._lock:
            if self._stuck() or self._busy >= self.threads + self.max_queued:
                raise StoreUnavailable(
                    f"all {self.threads} store threads are waiting for the store (a lock or a frozen"
                    " disk); retry shortly"
                )
            self._busy += 1
        try:
            future = asyncio.get_running_loop().run_in_executor(self._executor, self._call, fn, args)
        except RuntimeError:  # the executor is shut down (the server is stopping)
            with self._lock:
                self._busy -= 1
            raise StoreUnavailable("the server is stopping") from None
        wait = self.timeout_s if timeout_s is None else timeout_s
        try:
            return await asyncio.wait_for(asyncio.shield(future), wait)
        except TimeoutError:
            future.add_done_callback(_consume)
            raise StoreUnavailable(
                f"the store did not answer within {wait:g} s (locked or its disk frozen); retry shortly"
            ) from None

    def close(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)


def _consume(future: asyncio.Future) -> None:
    if not future.cancelled():
        future.exception()  # an abandoned call's error is not "never retrieved"


def get_store(request: Request) -> StoreGate:
    return request.app.state.store


@contextmanager
def pooled_db(request: Request) -> Iterator[sqlite_utils.Database]:
    """A pooled connection for code that is not a route dependency (an event stream's polls)."""
    pool: ConnectionPool = request.app.state.db_pool
    db = pool.acquire()
    try:
        yield db
    finally:
        pool.release(db)


def last_event_position(last_event_id: str | None) -> int | None:
    """The ``Last-Event-ID`` header as a log position (None when absent), or a 422 naming it.

    Checked like ``?after=``: decimal digits only (no sign, no ``_``, no spaces), 0 to 2^53 - 1.
    """
    if last_event_id is None:
        return None
    field = "header.Last-Event-ID"
    if not last_event_id.isascii() or not last_event_id.isdigit():
        message = "expected an event id (a non-negative decimal integer)"
        raise ApiError(422, f"{field}: {message}, got {last_event_id[:40]!r}", [(field, message)])
    if len(last_event_id) > 16 or int(last_event_id) > MAX_ID:
        message = f"an event id is at most {MAX_ID} (2^53 - 1)"
        raise ApiError(422, f"{field}: {message}, got {last_event_id[:40]!r}", [(field, message)])
    return int(last_event_id)


async def get_db(request: Request) -> AsyncIterator[sqlite_utils.Database]:
    # async: taking and returning a pooled connection needs no trip through the thread pool. The
    # read-only GET routes are async too and query on the event loop: in WAL mode a reader never
    # waits for a lock, and their queries take well under a millisecond (BENCHMARKS.md).
    with pooled_db(request) as db:
        yield db


def get_runner(request: Request) -> JobRunner:
    return request.app.state.runner


SettingsDep = Annotated[Settings, Depends(get_settings)]
DbDep = Annotated[sqlite_utils.Database, Depends(get_db)]
RunnerDep = Annotated[JobRunner, Depends(get_runner)]
StoreDep = Annotated[StoreGate, Depends(get_store)]


def require_write_token(request: Request) -> None:
    """With THERMOPT_API_TOKEN set, a write needs ``Authorization: Bearer <token>``."""
    token = request.app.state.settings.api_token
    if not token:
        return
    header = request.headers.get("authorization", "")
    scheme, _, given = header.partition(" ")
    if scheme.lower() != "bearer" or not hmac.compare_digest(given.strip().encode(), token.encode()):
        raise ApiError(
            401,
            "Authorization: this server requires 'Authorization: Bearer <token>' for writes "
            "(THERMOPT_API_TOKEN)",
            [("header.Authorization", "missing or wrong bearer token")],
            headers={"WWW-Authenticate": 'Bearer realm="thermopt"'},
        )


WriteAuth = Depends(require_write_token)
