"""A real cell in the loop: the supervisory system fetches the next cycle and posts its measurement."""

from __future__ import annotations

import json
from typing import Any

from fastapi import APIRouter, status
from fastapi.responses import JSONResponse, Response

from thermopt_core.cell import Motion, PlcWait, Task, load_task

from ...schemas.jobs import CellCycleRequest, CellMeasurement
from ...store import jobs as store
from ...store.transactions import utc_now, write_transaction
from ..deps import DbDep, PathId, WriteAuth
from ..errors import ApiError

router = APIRouter(prefix="/jobs/{job_id}/cell", tags=["external cell"])


def _external_job(db, job_id: PathId) -> dict[str, Any]:
    job = store.get_job(db, job_id)
    if job["spec"].get("cell") != "external":
        raise ApiError(
            409,
            f"job {job_id} runs on the simulated cell; no external cell takes part",
            [("job_id", "not an external-cell job")],
        )
    return job


def _check_segments(body: CellMeasurement, task: Task) -> None:
    """The segments must be the task's: each motion once, as many PLC waits, inside the samples."""
    segs = body.segments or []
    motions = sorted(g.motion_index for g in segs if g.kind == "motion")
    n_motions = sum(1 for seg in task.cycle if isinstance(seg, Motion))
    if motions != list(range(n_motions)):
        raise ApiError(
            422,
            f"segments: the task {task.name!r} has motions 0..{n_motions - 1}, each once; got {motions}",
            [("body.segments", "motion indices")],
        )
    waits = sum(1 for g in segs if g.kind == "plc_wait")
    n_waits = sum(1 for seg in task.cycle if isinstance(seg, PlcWait))
    if waits != n_waits:
        raise ApiError(
            422,
            f"segments: the task {task.name!r} has {n_waits} PLC waits, the measurement {waits}",
            [("body.segments", "PLC waits")],
        )
    t0, t1 = body.t_s[0], body.t_s[-1]
    if any(g.start_s < t0 - 1e-9 or g.end_s > t1 + 1e-9 for g in segs):
        raise ApiError(
            422,
            f"segments: every segment must lie within the samples' span [{t0}, {t1}] s",
            [("body.segments", "outside the samples")],
        )


@router.get(
    "/next-cycle",
    responses={200: {"model": CellCycleRequest}, 204: {"description": "no cycle is waiting for the cell"}},
)
def get_next_cell_cycle(job_id: PathId, db: DbDep) -> Response:
    """The oldest cycle requested and not yet measured; 204 when none waits (poll again)."""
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
def post_cell_measurement(job_id: PathId, body: CellMeasurement, db: DbDep) -> JSONResponse:
    """The measured cycle; posting the same measurement again is harmless (200)."""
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
