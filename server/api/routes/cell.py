"""A real cell in the loop: the supervisory system fetches the next cycle and posts its measurement."""

from __future__ import annotations

import bisect
import json
from typing import Any

import numpy as np
from fastapi import APIRouter, status
from fastapi.responses import JSONResponse, Response

from thermopt_core.cell import Gripper, Motion, Pause, PlcWait, Task, load_task
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.model import ThermalModel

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


# A measured torque or joint speed beyond this multiple of the robot's peak torque or velocity
# limit is no drive's: a unit slip or a sensor fault (a drive limits its current near the peak).
_PHYSICAL_FACTOR = 5.0
# How far (rad) a measured joint position may lie outside the joint's range (encoder offsets).
_RANGE_SLACK_RAD = 0.05


def _first_beyond(arr: np.ndarray, limit: np.ndarray) -> tuple[int, int] | None:
    """(sample, joint) of the first |value| of ``arr`` (N, 6) above ``limit`` (6,), or None."""
    bad = np.argwhere(np.abs(arr) > limit)
    return None if bad.size == 0 else (int(bad[0][0]), int(bad[0][1]))


def _check_physics(body: CellMeasurement, task: Task) -> None:
    """Values no robot records: a cycle time its samples contradict, torques or speeds many times
    the robot's peaks, positions outside the joint ranges, a cycle without any torque, motion
    durations that are not the task's motions. Refused by field (422) before anything is stored:
    one such cycle among the noise repeats would make every later judgement of the job wrong."""
    robot = default_rx90()
    t = body.t_s
    period = float(np.median(np.diff(t)))
    tol = max(2.0 * period, 1e-3 * body.cycle_time_s)
    if abs(body.cycle_time_s - t[-1]) > tol:
        raise ApiError(
            422,
            f"cycle_time_s: {body.cycle_time_s:g} s, but the samples span {t[-1]:g} s (t_s[-1]); the cycle "
            f"time is its samples' span, to two sample periods or 0.1 % of the cycle, whichever is more "
            f"({tol:.3g} s here)",
            [("body.cycle_time_s", "contradicts the samples' span")],
        )
    names = robot.joint_names
    torque = np.asarray(body.torque_nm, dtype=float)
    for field, rows, limit, what, unit in (
        ("torque_nm", torque, robot.peak_torque, "peak torque", "N·m"),
        ("qd_rad_s", np.asarray(body.qd_rad_s, dtype=float), robot.velocity_limit, "velocity limit", "rad/s"),
    ):
        hit = _first_beyond(rows, _PHYSICAL_FACTOR * limit)
        if hit is not None:
            i, j = hit
            raise ApiError(
                422,
                f"{field}[{i}][{j}]: {rows[i, j]:g} {unit}, more than {_PHYSICAL_FACTOR:g}× {names[j]}'s "
                f"{what} ({limit[j]:g} {unit}): a unit slip or a sensor fault",
                [(f"body.{field}", f"beyond {_PHYSICAL_FACTOR:g}× the {what}")],
            )
    if not np.any(torque):
        raise ApiError(
            422,
            "torque_nm: every sample of every joint is 0 N·m; a robot holding itself against gravity "
            "is never at 0 (a sensor not recording?)",
            [("body.torque_nm", "all zero")],
        )
    if body.q_rad is not None:
        q = np.asarray(body.q_rad, dtype=float)
        lo = robot.model.lowerPositionLimit - _RANGE_SLACK_RAD
        hi = robot.model.upperPositionLimit + _RANGE_SLACK_RAD
        bad = np.argwhere((q < lo) | (q > hi))
        if bad.size:
            i, j = (int(v) for v in bad[0])
            raise ApiError(
                422,
                f"q_rad[{i}][{j}]: {q[i, j]:g} rad, outside {names[j]}'s range "
                f"[{lo[j] + _RANGE_SLACK_RAD:.4f}, {hi[j] - _RANGE_SLACK_RAD:.4f}] rad",
                [("body.q_rad", "outside the joint ranges")],
            )
    if body.motion_durations_s is not None:
        d = body.motion_durations_s
        n = len(task.motions)
        if len(d) != n:
            raise ApiError(
                422,
                f"motion_durations_s: {len(d)} values; the task {task.name!r} has {n} motions",
                [("body.motion_durations_s", f"needs {n} values")],
            )
        if any(x < 0 for x in d) or sum(d) > body.cycle_time_s + tol:
            raise ApiError(
                422,
                f"motion_durations_s: each ≥ 0 s and together at most the cycle time "
                f"({body.cycle_time_s:g} s); got {d}",
                [("body.motion_durations_s", "negative, or longer than the cycle")],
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
    spec = job["spec"]
    thermal = ThermalModel.from_dict(spec["thermal_model"])
    if spec.get("t_max_c") is not None:  # (what the job's worker optimises against)
        thermal = thermal.with_limits(t_max_c=spec["t_max_c"])
    body = CellCycleRequest(
        job_id=job_id,
        cycle_index=row[0],
        task=spec["task"],
        motions=json.loads(row[1])["motions"],
        thermal_model=thermal.to_dict(),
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
    task = load_task(job["spec"]["task"])
    _check_physics(body, task)
    if body.segments is not None:
        _check_segments(body, task)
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
