"""GET /api/v1/events: one multiplexed stream of every job's events, for the dashboard."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Header, Query, Request
from fastapi.sse import EventSourceResponse, ServerSentEvent

from ...schemas.common import MAX_ID
from ...store import jobs as store
from ...store.errors import StoreError
from ..deps import STREAM_POLL_S, StoreDep, last_event_position
from ..strict_json import StrictJsonRoute

router = APIRouter(tags=["events"], route_class=StrictJsonRoute)


def stream_start(
    last_event_id: Annotated[str | None, Header()] = None,
    after: Annotated[
        int | None, Query(ge=0, le=MAX_ID, description="events with id > after; default: from now")
    ] = None,
) -> int | None:
    position = last_event_position(last_event_id)
    return after if position is None else position


def _fetch(db, after: int | None) -> tuple[list[dict[str, Any]], int | None]:
    if after is None:
        return [], store.last_event_id(db)
    rows = store.stream_after(db, after, 500)
    return rows, rows[-1]["id"] if rows else after


@router.get("/events", response_class=EventSourceResponse)
async def stream_events(
    request: Request, store_: StoreDep, pos: Annotated[int | None, Depends(stream_start)]
) -> AsyncIterator[ServerSentEvent]:
    """Every job's events as they are written (``event`` = kind, ``id`` = position in the global log;
    ``data`` carries ``job_id`` and ``seq``). Never ends; resume with ``Last-Event-ID``."""
    yield ServerSentEvent(comment="thermopt events", retry=2000)
    while True:
        try:
            rows, pos = await store_.run(_fetch, pos)
        except StoreError:  # a stalled store: the stream waits for it
            rows = []
        for r in rows:
            envelope = f'{{"job_id":{r["job_id"]},"seq":{r["seq"]},"data":{r["data"]}}}'
            yield ServerSentEvent(id=str(r["id"]), event=r["kind"], raw_data=envelope)
        if not rows:
            if await request.is_disconnected():
                return
            await asyncio.sleep(STREAM_POLL_S)
