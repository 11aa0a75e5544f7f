"""A real cell in the loop: the supervisory system fetches the next cycle and posts its measurement."""

from __future__ import annotations

import bisect
import json
from typing import Any

from fastapi import APIRouter, status
from fastapi.responses import JSONResponse, Response

from thermopt_core.cell import Gripper, Motion, Pause, PlcWait, Task, load_task

from ...schemas.jobs import CellCycleRequest, CellMeasurement
from ...store import jobs as store
from ...store.transactions import utc_now, write_transaction
from ..deps import PathId, StoreDep, WriteAuth
from ..errors import ApiError
from ..strict_json import StrictJsonRoute

router = APIRouter(prefix="/jobs/{job_id}/cell", tags=["external cell"], route_class=StrictJsonRoute)


def _external_job(db, job_id: PathId) -> dict[str, Any]:
    job = store.get_job(db, job_id)
    if job["spec"].get("cell") != "external":
        raise ApiError(
            409,
            f"job {job_id} runs on the simulated cell; no external cell takes part",
            [("job_id", "not an external-cell job")],
        )
    return job


_KINDS = {Motion: "motion", Pause: "pause", PlcWait: "plc_wait", Gripper: "gripper"}


def _check_segments(body: CellMeasurement, task: Task) -> None:
    """The segments must be the task's, in its order (motions numbered in turn), one after the
    other within the samples, and each motion must hold at least one sample."""
    segs = body.segments or []
    expected = [_KINDS[type(seg)] for seg in task.cycle]
    if [g.kind for g in segs] != expected:
        raise ApiError(
            422,
            f"segments: the task {task.name!r} runs {', '.join(expected)}; "
            f"got {', '.join(g.kind for g in segs)}",
            [("body.segments", "not the task's segments in order")],
        )
    motions = [g.motion_index for g in segs if g.kind == "motion"]
    if motions != list(range(len(motions))):
        raise ApiError(
            422,
            f"segments: motions are numbered 0, 1, … in cycle order; got {motions}",
            [("body.segments", "motion indices")],
        )
    t = body.t_s
    if any(b.start_s < a.end_s - 1e-9 for a, b in zip(segs, segs[1:], strict=False)):
        raise ApiError(
            422,
            "segments: each segment must start where the previous one ended or later",
            [("body.segments", "overlapping or out of order")],
        )
    if segs and (segs[0].start_s < t[0] - 1e-9 or segs[-1].end_s > t[-1] + 1e-9):
        raise ApiError(
            422,
            f"segments: every segment must lie within the samples' span [{t[0]}, {t[-1]}] s",
            [("body.segments", "outside the samples")],
        )
    for g in segs:
        if g.kind == "motion" and bisect.bisect_left(t, g.start_s - 1e-9) >= bisect.bisect_left(
            t, g.end_s - 1e-9
        ):
            raise ApiError(
                422,
                f"segments: motion {g.motion_index} ({g.start_s}–{g.end_s} s) holds no sample",
                [("body.segments", "a motion without samples")],
            )


@router.get(
    "/next-cycle",
    responses={200: {"model": CellCycleRequest}, 204: {"description": "no cycle is waiting for the cell"}},
)
async def get_next_cell_cycle(job_id: PathId, store_: StoreDep) -> Response:
    """The oldest cycle requested and not yet measured; 204 when none waits (poll again)."""
    return await store_.run(_next_cycle, job_id)


def _next_cycle(db, job_id: int) -> Response:
    job = _external_job(db, job_id)
    row = db.execute(
        "SELECT cycle_index, command, requested_at FROM cell_cycles WHERE job_id = ? AND measurement IS NULL"
        " ORDER BY cycle_index LIMIT 1",
        [job_id],
    ).fetchone()
    if row is None or job["status"] in store.TERMINAL:
        return Response(status_code=204, headers={"X-Job-Status": job["status"]})
    body = CellCycleRequest(
        job_id=job_id,
        cycle_index=row[0],
        task=job["spec"]["task"],
        motions=json.loads(row[1])["motions"],
        requested_at=row[2],
    )
    return JSONResponse(body.model_dump(mode="json"), headers={"X-Job-Status": job["status"]})


@router.post("/measurements", status_code=status.HTTP_201_CREATED, dependencies=[WriteAuth])
async def post_cell_measurement(job_id: PathId, body: CellMeasurement, store_: StoreDep) -> JSONResponse:
    """The measured cycle; posting the same measurement again is harmless (200)."""
    return await store_.run(_record_measurement, job_id, body)


def _record_measurement(db, job_id: int, body: CellMeasurement) -> JSONResponse:
    job = _external_job(db, job_id)
    if job["status"] in store.TERMINAL:
        raise ApiError(
            409,
            f"job {job_id} is {job['status']}; it takes no more measurements",
            [("job_id", job["status"])],
        )
    if body.segments is not None:
        _check_segments(body, load_task(job["spec"]["task"]))
    data = json.dumps(body.model_dump(mode="json", exclude={"cycle_index"}))
    with write_transaction(db):
        (st,) = db.execute("SELECT status FROM jobs WHERE id = ?", [job_id]).fetchone()
        if st in store.TERMINAL:  # finished between the check above and this transaction
            raise ApiError(409, f"job {job_id} is {st}; it takes no more measurements", [("job_id", st)])
        row = db.execute(
            "SELECT measurement FROM cell_cycles WHERE job_id = ? AND cycle_index = ?",
            [job_id, body.cycle_index],
        ).fetchone()
        if row is None:
            raise ApiError(
                409,
                f"cycle {body.cycle_index} of job {job_id} was not requested; "
                "GET next-cycle for the one to run",
                [("body.cycle_index", "not requested")],
            )
        if row[0] is not None:
            if row[0] == data:
                return JSONResponse({"cycle_index": body.cycle_index, "accepted": True, "replayed": True})
            raise ApiError(
                409,
                f"cycle {body.cycle_index} already has a different measurement",
                [("body.cycle_index", "already measured")],
            )
        db.execute(
            "UPDATE cell_cycles SET measurement = ?, measured_at = ? WHERE job_id = ? AND cycle_index = ?",
            [data, utc_now(), job_id, body.cycle_index],
        )
    return JSONResponse(
        {"cycle_index": body.cycle_index, "accepted": True, "replayed": False}, status_code=201
    )
