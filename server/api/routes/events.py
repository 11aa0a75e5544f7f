"""GET /api/v1/events: one multiplexed stream of every job's events, for the dashboard."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Annotated, Any

import anyio
from fastapi import APIRouter, Depends, Header, Query, Request
from fastapi.sse import EventSourceResponse, ServerSentEvent

from ...schemas.common import MAX_ID
from ...settings import Settings
from ...store import jobs as store
from ...store.database import open_database
from ..errors import ApiError

router = APIRouter(tags=["events"])

STREAM_POLL_S = 0.25


def stream_start(
    last_event_id: Annotated[str | None, Header()] = None,
    after: Annotated[
        int | None, Query(ge=0, le=MAX_ID, description="events with id > after; default: from now")
    ] = None,
) -> int | None:
    if last_event_id is not None:
        try:
            return min(max(int(last_event_id), 0), MAX_ID)
        except ValueError:
            raise ApiError(
                422,
                f"header.Last-Event-ID: expected an event id (integer), got {last_event_id!r}",
                [("header.Last-Event-ID", "expected an integer")],
            ) from None
    return after


def _fetch(settings: Settings, after: int | None) -> tuple[list[dict[str, Any]], int]:
    db = open_database(settings.database_path)
    try:
        if after is None:
            return [], store.last_event_id(db)
        rows = store.stream_after(db, after, 500)
        return rows, rows[-1]["id"] if rows else after
    finally:
        db.close()


@router.get("/events", response_class=EventSourceResponse)
async def stream_events(
    request: Request, pos: Annotated[int | None, Depends(stream_start)]
) -> AsyncIterator[ServerSentEvent]:
    """Every job's events as they are written (``event`` = kind, ``id`` = position in the global log;
    ``data`` carries ``job_id`` and ``seq``). Never ends; resume with ``Last-Event-ID``."""
    settings: Settings = request.app.state.settings
    yield ServerSentEvent(comment="thermopt events", retry=2000)
    while True:
        rows, pos = await anyio.to_thread.run_sync(_fetch, settings, pos)
        for r in rows:
            envelope = f'{{"job_id":{r["job_id"]},"seq":{r["seq"]},"data":{r["data"]}}}'
            yield ServerSentEvent(id=str(r["id"]), event=r["kind"], raw_data=envelope)
        if not rows:
            if await request.is_disconnected():
                return
            await asyncio.sleep(STREAM_POLL_S)
