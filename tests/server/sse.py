"""A small Server-Sent Events reader for the tests (the wire format of the WHATWG spec)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass

import httpx


@dataclass
class Event:
    id: str | None
    event: str
    data: str

    @property
    def json(self):
        return json.loads(self.data)


def read_events(response: httpx.Response) -> Iterator[Event]:
    """Yield the events of a streaming response as they arrive (comments skipped)."""
    ev_id, ev, data = None, "message", []
    for line in response.iter_lines():
        if line == "":
            if data:
                yield Event(ev_id, ev, "\n".join(data))
            ev_id, ev, data = None, "message", []
            continue
        if line.startswith(":"):
            continue
        field, _, value = line.partition(":")
        value = value.removeprefix(" ")
        if field == "id":
            ev_id = value
        elif field == "event":
            ev = value
        elif field == "data":
            data.append(value)
