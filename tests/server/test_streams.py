"""Live streams on a real server: the SSE stream equals the stored history and resumes by Last-Event-ID."""

from __future__ import annotations

import json

import httpx

from .conftest import LiveServer, history, wait_for_job
from .sse import read_events


def _start(c: httpx.Client, cycles: int = 15, pace: float = 0.1) -> int:
    r = c.post(
        "/api/v1/jobs", json={"kind": "optimisation", "task_id": 1, "max_cycles": cycles, "pace_s": pace}
    )
    assert r.status_code == 202
    return r.json()["id"]


def test_job_stream_equals_history_and_resumes_without_gap(live_server: LiveServer):
    with live_server.client() as c:
        job_id = _start(c)
        first = []
        with c.stream("GET", f"/api/v1/jobs/{job_id}/events") as resp:
            assert resp.headers["content-type"].startswith("text/event-stream")
            for ev in read_events(resp):
                first.append(ev)
                if len(first) == 6:
                    break  # the client goes away mid-job
        last_id = first[-1].id
        with c.stream("GET", f"/api/v1/jobs/{job_id}/events", headers={"Last-Event-ID": last_id}) as resp:
            rest = list(read_events(resp))  # ends after the final status
        streamed = first + rest
        stored = history(c, job_id)
        assert [int(e.id) for e in streamed] == [e["seq"] for e in stored] == list(range(1, len(stored) + 1))
        assert [e.event for e in streamed] == [e["kind"] for e in stored]
        assert [e.json for e in streamed] == [e["data"] for e in stored]
        assert streamed[-1].event == "status" and streamed[-1].json["status"] == "succeeded"
        # a finished job's stream replays from any position and ends
        with c.stream("GET", f"/api/v1/jobs/{job_id}/events", params={"after": len(stored) - 2}) as resp:
            tail = list(read_events(resp))
        assert [int(e.id) for e in tail] == [len(stored) - 1, len(stored)]


def test_multiplexed_stream_carries_every_job(live_server: LiveServer):
    with live_server.client() as c:
        a, b = _start(c, 6, 0.05), _start(c, 6, 0.05)
        seen: dict[int, list] = {a: [], b: []}
        done = set()
        with c.stream("GET", "/api/v1/events", params={"after": 0}) as resp:
            last = 0
            for ev in read_events(resp):
                assert int(ev.id) > last
                last = int(ev.id)
                env = ev.json
                seen[env["job_id"]].append((env["seq"], ev.event, env["data"]))
                if ev.event == "status" and env["data"]["status"] == "succeeded":
                    done.add(env["job_id"])
                if done == {a, b}:
                    break
        for job_id in (a, b):
            wait_for_job(c, job_id)
            stored = history(c, job_id)
            assert seen[job_id] == [(e["seq"], e["kind"], e["data"]) for e in stored]
        bad = c.get("/api/v1/events", headers={"Last-Event-ID": "yesterday"})
        assert bad.status_code == 422 and json.loads(bad.text)["errors"][0]["field"] == "header.Last-Event-ID"
