"""Dependencies of the routes: settings, a store connection per request, the job runner, auth."""

from __future__ import annotations

import hmac
import queue
from collections.abc import AsyncIterator, Iterator
from contextlib import contextmanager
from typing import Annotated

import sqlite_utils
from fastapi import Depends, Path, Query, Request

from ..jobs import JobRunner
from ..schemas.common import MAX_ID
from ..settings import Settings
from ..store.database import open_database
from .errors import ApiError

__all__ = [
    "DbDep",
    "PathId",
    "Position",
    "RunnerDep",
    "STREAM_POLL_S",
    "SettingsDep",
    "WriteAuth",
    "last_event_position",
    "pooled_db",
    "require_write_token",
]

STREAM_POLL_S = 0.25  # how often an event stream looks for new rows

# Ids in paths and log positions in queries: bounded like SQLite's 64-bit integers.
PathId = Annotated[int, Path(ge=1, le=MAX_ID)]
Position = Annotated[int, Query(ge=0, le=MAX_ID, description="return events after this position")]


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


class ConnectionPool:
    """Open store connections kept for reuse: one request holds one at a time.

    Opening a connection (and its PRAGMAs) costs about 0.5 ms, a third of a small GET.
    """

    def __init__(self, path, size: int = 32) -> None:
        self.path, self.size = path, size
        self._free: queue.SimpleQueue[sqlite_utils.Database] = queue.SimpleQueue()

    def acquire(self) -> sqlite_utils.Database:
        try:
            return self._free.get_nowait()
        except queue.Empty:
            return open_database(self.path)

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
    """The ``Last-Event-ID`` header as a log position (None when absent), or a 422 naming it."""
    if last_event_id is None:
        return None
    try:
        return min(max(int(last_event_id), 0), MAX_ID)
    except ValueError:
        raise ApiError(
            422,
            f"header.Last-Event-ID: expected an event id (integer), got {last_event_id!r}",
            [("header.Last-Event-ID", "expected an integer")],
        ) from None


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
