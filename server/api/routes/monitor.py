"""Monitor jobs (issue 17): their spec, the alarms so far, and the one-call re-optimisation."""

from __future__ import annotations

import json
from typing import Any

from fastapi import APIRouter, status

from ...schemas.jobs import MonitorCreate
from ...store import jobs as store
from ...store.errors import NotFound
from ..deps import DbDep, PathId, WriteAuth
from ..errors import ApiError
from .jobs import resolve_optimisation

router = APIRouter(prefix="/jobs", tags=["jobs"])


def _unprocessable(field: str, message: str) -> ApiError:
    return ApiError(422, f"{field}: {message}", [(field, message)])


def resolve_monitor(db, body: MonitorCreate) -> tuple[dict[str, Any], str]:
    """The spec: the request, the task and thermal model copied, and the optimisation's best setting."""
    from ...schemas.jobs import OptimisationCreate

    opt_body = OptimisationCreate(
        kind="optimisation",
        task_id=body.task_id,
        thermal_model_id=body.thermal_model_id,
        t_max_c=body.t_max_c,
    )
    base, _ = resolve_optimisation(db, opt_body)
    if body.t_max_c is not None:
        from thermopt_core.thermal.model import ThermalModel, ThermalModelError

        try:
            ThermalModel.from_dict(base["thermal_model"]).with_limits(t_max_c=body.t_max_c)
        except ThermalModelError as exc:
            raise _unprocessable("body.t_max_c", str(exc)) from None
    settings = None
    if body.optimisation_job_id is not None:
        try:
            job = store.get_job(db, body.optimisation_job_id)
        except NotFound as exc:
            raise _unprocessable("body.optimisation_job_id", str(exc)) from None
        if job["kind"] != "optimisation" or job["result"] is None or not job["result"].get("x_best"):
            raise _unprocessable(
                "body.optimisation_job_id",
                f"job {job['id']} is not a finished optimisation with a best setting",
            )
        if job["spec"].get("task_name") != base["task_name"]:
            raise _unprocessable("body.optimisation_job_id", f"job {job['id']} optimised another task")
        settings = {"result": job["result"]}
    spec = body.model_dump(mode="json") | {
        "task": base["task"],
        "thermal_model": base["thermal_model"],
        "thermal_model_id": base["thermal_model_id"],
        "task_name": base["task_name"],
        "settings": settings,
    }
    label = body.label or f"monitor {base['task_name']} · {body.hours:g} h"
    return spec, label


def _monitor_job(db, job_id: int) -> dict[str, Any]:
    job = store.get_job(db, job_id)
    if job["kind"] != "monitor":
        raise ApiError(409, f"job {job_id} is an {job['kind']} job, not a monitor", [("job_id", job["kind"])])
    return job


@router.get("/{job_id}/alarms")
def get_job_alarms(job_id: PathId, db: DbDep) -> dict[str, Any]:
    """The alarms a monitor job raised so far, oldest first."""
    _monitor_job(db, job_id)
    rows = store.events_after(db, job_id, 0, limit=10000, kind="alarm")
    return {"job_id": job_id, "alarms": [json.loads(r["data"]) for r in rows]}


@router.post("/{job_id}/reoptimise", status_code=status.HTTP_202_ACCEPTED, dependencies=[WriteAuth])
def request_reoptimisation(job_id: PathId, db: DbDep) -> dict[str, Any]:
    """Ask a running monitor job to re-optimise with its corrected model (warm start), at its next step."""
    job = _monitor_job(db, job_id)
    if job["status"] in store.TERMINAL:
        raise ApiError(409, f"job {job_id} is {job['status']}", [("job_id", job["status"])])
    seq = store.append_event(db, job_id, "request", {"action": "reoptimise"})
    return {"job_id": job_id, "requested": "reoptimise", "seq": seq}
