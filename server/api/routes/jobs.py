"""Jobs: start an identification or an optimisation, follow it, cancel it, read its history and result."""

from __future__ import annotations

import asyncio
import hashlib
import json
from collections.abc import AsyncIterator
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, Body, Depends, Header, Query, Request, status
from fastapi.responses import JSONResponse, Response
from fastapi.sse import EventSourceResponse, ServerSentEvent

from thermopt_core.cell import Task
from thermopt_core.robot import default_rx90
from thermopt_core.thermal import ThermalModel, ThermalModelError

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
from ...store.errors import Conflict, NotFound, StoreError
from ..deps import STREAM_POLL_S, PathId, RunnerDep, StoreDep, WriteAuth, last_event_position
from ..errors import ApiError
from ..strict_json import StrictJsonRoute
from .tasks import check_task

router = APIRouter(prefix="/jobs", tags=["jobs"], route_class=StrictJsonRoute)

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
    check_t_max(task, ThermalModel.from_dict(model_row["model"]), body.t_max_c)
    spec = body.model_dump(mode="json") | {
        "thermal_model_id": model_row["id"],
        "task": task_row["definition"],
        "thermal_model": model_row["model"],
        "task_name": task_row["name"],
    }
    label = body.label or f"{task_row['name']} · {body.method} · {body.penalty} + {body.solver}"
    return spec, label


def rest_temperature_c(task: Task, model: ThermalModel) -> np.ndarray:
    """The stabilised temperature (m,) °C of the robot held still, at the coolest of the task's poses
    (gravity torques only, eq. 1 with q̇ = 0): no cycle of the task settles below it."""
    robot = default_rx90()
    poses = [task.pose(task.start)] + [task.pose(m.target) for _, m in task.motions]
    gravity = robot.gravity(np.vstack(poses))  # (K, n) N·m
    return model.predict(gravity**2, np.zeros_like(gravity)).min(axis=0)


def check_t_max(task: Task, model: ThermalModel, t_max_c: float | list[float] | None) -> None:
    """T_max (the override, else the model's) above what the robot reaches at rest: a 422 otherwise."""
    field = "body.t_max_c" if t_max_c is not None else "body.thermal_model_id"
    try:
        limited = model if t_max_c is None else model.with_limits(t_max_c=t_max_c)
    except ThermalModelError as exc:
        raise _unprocessable(field, str(exc).removeprefix("t_max_c: ")) from None
    why = limited.extrapolation()
    if why is not None:
        raise _unprocessable(field, why)
    rest = rest_temperature_c(task, model)
    below = np.flatnonzero(limited.t_max_c <= rest)
    if below.size:
        i = int(below[0])
        raise _unprocessable(
            field,
            f"T_max {limited.t_max_c[i]:g} °C at {model.point_names[i]} is not above {rest[i]:.1f} °C,"
            f" what the robot reaches at rest under this model (task {task.name!r}); no cycle can respect it",
        )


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
async def create_job(
    store_: StoreDep,
    runner: RunnerDep,
    body: Annotated[JobCreate, Body()],
    idempotency_key: Annotated[str | None, Header(min_length=1, max_length=200)] = None,
) -> JSONResponse:
    """Queue a job. Retrying with the same ``Idempotency-Key`` returns the same job."""
    payload = body.model_dump(mode="json")
    digest = hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()

    def create(db) -> tuple[dict[str, Any], bool]:
        if idempotency_key is not None:
            row = db.execute(
                "SELECT id, request_hash FROM jobs WHERE idempotency_key = ?", [idempotency_key]
            ).fetchone()
            if row is not None and row[1] == digest:
                return store.get_job(db, int(row[0])), True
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
        return store.get_job(db, job_id), not created

    row, replayed = await store_.run(create)
    if not replayed:
        runner.wake()
    return _accepted(row, replayed=replayed)


def _accepted(row: dict[str, Any], replayed: bool) -> JSONResponse:
    headers = {"Location": f"/api/v1/jobs/{row['id']}"}
    if replayed:
        headers["Idempotent-Replayed"] = "true"
    return JSONResponse(job_public(row).model_dump(mode="json"), status_code=202, headers=headers)


@router.get("")
async def list_jobs(
    store_: StoreDep,
    status_: Annotated[
        str | None, Query(alias="status", pattern="^(queued|running|succeeded|failed|cancelled|interrupted)$")
    ] = None,
    kind: Annotated[str | None, Query(pattern="^(identification|optimisation|monitor)$")] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> dict[str, Any]:
    """Newest first; ``items`` without results (GET the job for its result)."""
    rows, total = await store_.run(store.list_jobs, status_, kind, limit, offset)
    return {
        "items": [job_public(r).model_dump(mode="json") for r in rows],
        "total": total,
        "limit": limit,
        "offset": offset,
    }


@router.get("/{job_id}")
async def get_job(job_id: PathId, store_: StoreDep) -> JobPublic:
    return job_public(await store_.run(lambda db: store.get_job(db, job_id, public=True)))


@router.post("/{job_id}/cancel", status_code=status.HTTP_202_ACCEPTED, dependencies=[WriteAuth])
async def cancel_job(job_id: PathId, store_: StoreDep) -> JobPublic:
    """A queued job is cancelled at once; a running one before its next cycle."""
    return job_public(await store_.run(store.request_cancel, job_id))


def _event(r: dict[str, Any]) -> EventPublic:
    return EventPublic(**{**r, "data": json.loads(r["data"])})


@router.get("/{job_id}/history", response_model=HistoryPage)
async def get_job_history(
    job_id: PathId,
    store_: StoreDep,
    after: Annotated[int, Query(ge=0, le=MAX_ID, description="return events with seq > after")] = 0,
    limit: Annotated[int, Query(ge=1, le=1000)] = 200,
    kind: Annotated[
        str | None, Query(pattern="^(status|meta|cycle|progress|monitor|alarm|reoptimisation|request)$")
    ] = None,
) -> Response:
    """The job's event log, a page at a time: pass ``next_after`` back as ``after``."""

    def read(db) -> tuple[str, list[dict[str, Any]]]:
        (st,) = db.execute("SELECT status FROM jobs WHERE id = ?", [job_id]).fetchone() or (None,)
        if st is None:
            store.get_job(db, job_id)  # raises the 404
        return st, store.events_after(db, job_id, after, limit, kind)

    st, rows = await store_.run(read)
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


def _fetch_job_events(db, job_id: int, after: int) -> tuple[list[dict[str, Any]], str]:
    # The status first: events committed after this read are in the rows, so a terminal
    # status seen here always comes with its final event (or that event was sent before).
    (st,) = db.execute("SELECT status FROM jobs WHERE id = ?", [job_id]).fetchone()
    return store.events_after(db, job_id, after, 500), st


async def job_stream_start(
    job_id: PathId,
    store_: StoreDep,
    last_event_id: Annotated[str | None, Header()] = None,
    after: Annotated[
        int | None, Query(ge=0, le=MAX_ID, description="like Last-Event-ID: events with seq > after")
    ] = None,
) -> int:
    """Checked before the stream starts, so an unknown job is a 404, not a broken stream."""
    await store_.run(lambda db: store.get_job(db, job_id, public=True))
    position = last_event_position(last_event_id)
    return (after or 0) if position is None else position


@router.get("/{job_id}/events", response_class=EventSourceResponse)
async def stream_job_events(
    job_id: PathId, request: Request, store_: StoreDep, pos: Annotated[int, Depends(job_stream_start)]
) -> AsyncIterator[ServerSentEvent]:
    """Server-Sent Events: one per log entry (``event`` = kind, ``id`` = seq); ends after a final status.

    Reconnecting with ``Last-Event-ID`` resumes after that event, without gap or duplicate.
    """
    yield ServerSentEvent(comment="thermopt job events", retry=2000)
    while True:
        try:
            rows, st = await store_.run(_fetch_job_events, job_id, pos)
        except StoreError:  # a stalled store: the stream waits for it (the client sees no gap)
            rows, st = [], None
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
async def get_job_result(job_id: PathId, store_: StoreDep) -> dict[str, Any]:
    """The outcome once the job has finished: for an optimisation, the best feasible settings."""
    return await store_.run(_result, job_id)


def _result(db, job_id: int) -> dict[str, Any]:
    job = store.get_job(db, job_id, public=True)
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
async def export_job_result(job_id: PathId, fmt: Literal["json", "csv"], store_: StoreDep) -> Response:
    """The result as a file: ``json`` (descriptors per motion) or ``csv`` (sampled trajectories)."""

    def read(db) -> str | None:
        store.get_job(db, job_id, public=True)
        return store.get_artifact(db, job_id, f"export:{fmt}")

    data = await store_.run(read)
    if data is None:
        raise ApiError(404, f"job {job_id} has no {fmt} export (it has not finished with a feasible point)")
    media = "application/json" if fmt == "json" else "text/csv"
    return Response(
        data, media_type=media, headers={"Content-Disposition": f'attachment; filename="job-{job_id}.{fmt}"'}
    )


@router.get("/{job_id}/trajectories")
async def get_job_trajectories(job_id: PathId, store_: StoreDep) -> Response:
    """Measured traces of the nominal cycle and of the best feasible one (20 ms samples)."""

    def read(db) -> dict[str, str | None]:
        store.get_job(db, job_id, public=True)
        return {name: store.get_artifact(db, job_id, f"trace:{name}") for name in ("nominal", "best")}

    traces = await store_.run(read)
    # the stored JSON goes out as it is (no parse and re-encode on the event loop)
    parts = ",".join(f'"{name}":{data if data is not None else "null"}' for name, data in traces.items())
    return Response(f'{{"job_id":{job_id},{parts}}}', media_type="application/json")
