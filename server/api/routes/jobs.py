"""Jobs: start an identification or an optimisation, follow it, cancel it, read its history and result."""

from __future__ import annotations

import asyncio
import hashlib
import json
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Body, Depends, Header, Query, Request, status
from fastapi.responses import JSONResponse, Response
from fastapi.sse import EventSourceResponse, ServerSentEvent

from ...schemas.common import MAX_ID
from ...schemas.jobs import (
    EventPublic,
    HistoryPage,
    IdentificationCreate,
    JobCreate,
    JobPublic,
    MonitorCreate,
    OptimisationCreate,
)
from ...store import datasets as dstore
from ...store import jobs as store
from ...store import tasks as tstore
from ...store import thermal_models as mstore
from ...store.errors import Conflict, NotFound
from ..deps import STREAM_POLL_S, DbDep, PathId, RunnerDep, WriteAuth, last_event_position, pooled_db
from ..errors import ApiError
from .tasks import check_task

router = APIRouter(prefix="/jobs", tags=["jobs"])

RESOLVED_KEYS = ("task", "thermal_model")  # copies a job keeps of what it runs on; not echoed back


def job_public(row: dict[str, Any]) -> JobPublic:
    base = f"/api/v1/jobs/{row['id']}"
    links = {
        "self": base,
        "events": f"{base}/events",
        "history": f"{base}/history",
        "result": f"{base}/result",
    }
    if row["spec"].get("cell") == "external":
        links |= {"next_cycle": f"{base}/cell/next-cycle", "measurements": f"{base}/cell/measurements"}
    if row["kind"] == "optimisation":
        links["trajectories"] = f"{base}/trajectories"
    spec = {k: v for k, v in row["spec"].items() if k not in RESOLVED_KEYS}
    fields = {k: row.get(k) for k in JobPublic.model_fields if k not in ("spec", "links")}
    return JobPublic(**fields, spec=spec, links=links)


def _unprocessable(field: str, message: str) -> ApiError:
    return ApiError(422, f"{field}: {message}", [(field, message)])


def resolve_optimisation(db, body: OptimisationCreate) -> tuple[dict[str, Any], str]:
    """The job's spec: the request with copies of the task and thermal model it will run on."""
    try:
        task_row = tstore.get_task(db, body.task_id)
    except NotFound as exc:
        raise _unprocessable("body.task_id", str(exc)) from None
    task, problems = check_task(task_row["definition"])
    if task is None:  # pragma: no cover - stored tasks were validated
        raise _unprocessable("body.task_id", "; ".join(m for _, m in problems))
    try:
        model_row = (
            mstore.latest_thermal_model(db)
            if body.thermal_model_id is None
            else mstore.get_thermal_model(db, body.thermal_model_id)
        )
    except NotFound as exc:
        raise _unprocessable("body.thermal_model_id", str(exc)) from None
    points = len(model_row["model"]["point_names"])
    if isinstance(body.t_max_c, list) and len(body.t_max_c) != points:
        raise _unprocessable("body.t_max_c", f"{len(body.t_max_c)} values; the model has {points} points")
    spec = body.model_dump(mode="json") | {
        "thermal_model_id": model_row["id"],
        "task": task_row["definition"],
        "thermal_model": model_row["model"],
        "task_name": task_row["name"],
    }
    label = body.label or f"{task_row['name']} · {body.method} · {body.penalty} + {body.solver}"
    return spec, label


def _resolve_identification(db, body: IdentificationCreate) -> tuple[dict[str, Any], str]:
    if body.source == "dataset":
        try:
            ds = dstore.get_dataset(db, body.dataset_id, full=False)
        except NotFound as exc:
            raise _unprocessable("body.dataset_id", str(exc)) from None
        label = body.label or f"identify {body.name} from dataset {ds['name']} ({ds['runs']} runs)"
    else:
        label = body.label or f"identify {body.name}: {body.runs} simulated runs, seed {body.seed}"
    return body.model_dump(mode="json"), label


def _key_reused(job: str) -> ApiError:
    # As draft-ietf-httpapi-idempotency-key-header says: a key reused with another payload is a 422.
    return ApiError(
        422,
        f"header.Idempotency-Key: already used for {job} with a different request; use a new key per job",
        [("header.Idempotency-Key", "reused with a different request")],
    )


@router.post(
    "",
    status_code=status.HTTP_202_ACCEPTED,
    dependencies=[WriteAuth],
    responses={202: {"description": "queued; Location names the job"}},
)
def create_job(
    db: DbDep,
    runner: RunnerDep,
    body: Annotated[JobCreate, Body()],
    idempotency_key: Annotated[str | None, Header(min_length=1, max_length=200)] = None,
) -> JSONResponse:
    """Queue a job. Retrying with the same ``Idempotency-Key`` returns the same job."""
    payload = body.model_dump(mode="json")
    digest = hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()
    if idempotency_key is not None:
        row = db.execute(
            "SELECT id, request_hash FROM jobs WHERE idempotency_key = ?", [idempotency_key]
        ).fetchone()
        if row is not None and row[1] == digest:
            return _accepted(store.get_job(db, int(row[0])), replayed=True)
        if row is not None:
            raise _key_reused(f"job {row[0]}")
    if isinstance(body, OptimisationCreate):
        spec, label = resolve_optimisation(db, body)
    elif isinstance(body, MonitorCreate):
        from .monitor import resolve_monitor

        spec, label = resolve_monitor(db, body)
    else:
        spec, label = _resolve_identification(db, body)
    try:
        job_id, created = store.create_job(db, body.kind, spec, label, idempotency_key, digest)
    except Conflict:  # a concurrent request took the key with another body
        raise _key_reused("another job") from None
    runner.wake()
    return _accepted(store.get_job(db, job_id), replayed=not created)


def _accepted(row: dict[str, Any], replayed: bool) -> JSONResponse:
    headers = {"Location": f"/api/v1/jobs/{row['id']}"}
    if replayed:
        headers["Idempotent-Replayed"] = "true"
    return JSONResponse(job_public(row).model_dump(mode="json"), status_code=202, headers=headers)


@router.get("")
async def list_jobs(
    db: DbDep,
    status_: Annotated[
        str | None, Query(alias="status", pattern="^(queued|running|succeeded|failed|cancelled|interrupted)$")
    ] = None,
    kind: Annotated[str | None, Query(pattern="^(identification|optimisation|monitor)$")] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> dict[str, Any]:
    """Newest first; ``items`` without results (GET the job for its result)."""
    rows, total = store.list_jobs(db, status_, kind, limit, offset)
    return {
        "items": [job_public(r).model_dump(mode="json") for r in rows],
        "total": total,
        "limit": limit,
        "offset": offset,
    }


@router.get("/{job_id}")
async def get_job(job_id: PathId, db: DbDep) -> JobPublic:
    return job_public(store.get_job(db, job_id, public=True))


@router.post("/{job_id}/cancel", status_code=status.HTTP_202_ACCEPTED, dependencies=[WriteAuth])
def cancel_job(job_id: PathId, db: DbDep) -> JobPublic:
    """A queued job is cancelled at once; a running one before its next cycle."""
    return job_public(store.request_cancel(db, job_id))


def _event(r: dict[str, Any]) -> EventPublic:
    return EventPublic(**{**r, "data": json.loads(r["data"])})


@router.get("/{job_id}/history", response_model=HistoryPage)
async def get_job_history(
    job_id: PathId,
    db: DbDep,
    after: Annotated[int, Query(ge=0, le=MAX_ID, description="return events with seq > after")] = 0,
    limit: Annotated[int, Query(ge=1, le=1000)] = 200,
    kind: Annotated[
        str | None, Query(pattern="^(status|meta|cycle|progress|monitor|alarm|reoptimisation|request)$")
    ] = None,
) -> Response:
    """The job's event log, a page at a time: pass ``next_after`` back as ``after``."""
    (st,) = db.execute("SELECT status FROM jobs WHERE id = ?", [job_id]).fetchone() or (None,)
    if st is None:
        store.get_job(db, job_id)  # raises the 404
    rows = store.events_after(db, job_id, after, limit, kind)
    # The stored event JSON goes out as it is: no parse, no model, no re-encoding (the SSE stream
    # sends the same bytes).
    items = ",".join(
        f'{{"id":{r["id"]},"job_id":{r["job_id"]},"seq":{r["seq"]},"kind":{json.dumps(r["kind"])},'
        f'"data":{r["data"]},"created_at":{json.dumps(r["created_at"])}}}'
        for r in rows
    )
    tail = json.dumps(
        {
            "next_after": rows[-1]["seq"] if rows else after,
            "complete": len(rows) < limit and st in store.TERMINAL,
            "job_status": st,
        }
    )
    return Response(f'{{"items":[{items}],{tail[1:]}', media_type="application/json")


def _fetch_job_events(request: Request, job_id: int, after: int) -> tuple[list[dict[str, Any]], str]:
    with pooled_db(request) as db:
        # The status first: events committed after this read are in the rows, so a terminal
        # status seen here always comes with its final event (or that event was sent before).
        (st,) = db.execute("SELECT status FROM jobs WHERE id = ?", [job_id]).fetchone()
        return store.events_after(db, job_id, after, 500), st


def job_stream_start(
    job_id: PathId,
    db: DbDep,
    last_event_id: Annotated[str | None, Header()] = None,
    after: Annotated[
        int | None, Query(ge=0, le=MAX_ID, description="like Last-Event-ID: events with seq > after")
    ] = None,
) -> int:
    """Checked before the stream starts, so an unknown job is a 404, not a broken stream."""
    store.get_job(db, job_id)
    position = last_event_position(last_event_id)
    return (after or 0) if position is None else position


@router.get("/{job_id}/events", response_class=EventSourceResponse)
async def stream_job_events(
    job_id: PathId, request: Request, pos: Annotated[int, Depends(job_stream_start)]
) -> AsyncIterator[ServerSentEvent]:
    """Server-Sent Events: one per log entry (``event`` = kind, ``id`` = seq); ends after a final status.

    Reconnecting with ``Last-Event-ID`` resumes after that event, without gap or duplicate.
    """
    yield ServerSentEvent(comment="thermopt job events", retry=2000)
    while True:
        rows, st = _fetch_job_events(request, job_id, pos)  # a read on the event loop (deps.py)
        for r in rows:
            pos = r["seq"]
            yield ServerSentEvent(id=str(r["seq"]), event=r["kind"], raw_data=r["data"])
            if r["kind"] == "status" and json.loads(r["data"])["status"] in store.TERMINAL:
                return
        if not rows:
            if st in store.TERMINAL:
                return
            if await request.is_disconnected():
                return
            await asyncio.sleep(STREAM_POLL_S)


@router.get("/{job_id}/result")
def get_job_result(job_id: PathId, db: DbDep) -> dict[str, Any]:
    """The outcome once the job has finished: for an optimisation, the best feasible settings."""
    job = store.get_job(db, job_id)
    if job["result"] is None:
        raise ApiError(
            409,
            f"job {job_id} is {job['status']} and has no result"
            + ("" if job["status"] in store.TERMINAL else " yet; follow /events or poll the job"),
            [("job_id", job["status"])],
        )
    exports = {}
    for name in ("json", "csv"):
        if store.get_artifact(db, job_id, f"export:{name}") is not None:
            exports[name] = f"/api/v1/jobs/{job_id}/result/export.{name}"
    return {"job_id": job_id, "status": job["status"], "result": job["result"], "exports": exports}


@router.get(
    "/{job_id}/result/export.{fmt}",
    response_class=Response,
    responses={200: {"content": {"application/json": {}, "text/csv": {}}}},
)
def export_job_result(job_id: PathId, fmt: str, db: DbDep) -> Response:
    """The result as a file: ``json`` (descriptors per motion) or ``csv`` (sampled trajectories)."""
    if fmt not in ("json", "csv"):
        raise _unprocessable("path.fmt", "choose json or csv")
    store.get_job(db, job_id)
    data = store.get_artifact(db, job_id, f"export:{fmt}")
    if data is None:
        raise ApiError(404, f"job {job_id} has no {fmt} export (it has not finished with a feasible point)")
    media = "application/json" if fmt == "json" else "text/csv"
    return Response(
        data, media_type=media, headers={"Content-Disposition": f'attachment; filename="job-{job_id}.{fmt}"'}
    )


@router.get("/{job_id}/trajectories")
def get_job_trajectories(job_id: PathId, db: DbDep) -> dict[str, Any]:
    """Measured traces of the nominal cycle and of the best feasible one (20 ms samples)."""
    store.get_job(db, job_id)
    out: dict[str, Any] = {"job_id": job_id}
    for name in ("nominal", "best"):
        data = store.get_artifact(db, job_id, f"trace:{name}")
        out[name] = None if data is None else json.loads(data)
    return out
