"""Monitor jobs (issue 17): their spec, the alarms so far, the one-call re-optimisation, the warm-up view,
and a thermal model's transient part (time constants)."""

from __future__ import annotations

import json
from typing import Any

from fastapi import APIRouter, status

from thermopt_core.optimize.results import has_answer

from ...schemas.jobs import MonitorCreate
from ...store import jobs as store
from ...store import thermal_models as mstore
from ...store.errors import NotFound
from ..deps import DbDep, PathId, WriteAuth
from ..errors import ApiError
from ..strict_json import StrictJsonRoute
from .jobs import resolve_optimisation

router = APIRouter(tags=["jobs"], route_class=StrictJsonRoute)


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
        if job["kind"] != "optimisation" or job["result"] is None or not has_answer(job["result"]):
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


def _monitor_job(db, job_id: int, what: str) -> dict[str, Any]:
    """The job, or a 409 saying that only monitor jobs have ``what``."""
    job = store.get_job(db, job_id)
    if job["kind"] != "monitor":
        message = f"job {job_id} is an {job['kind']} job; only monitor jobs {what}"
        raise ApiError(409, message, [("job_id", message)])
    return job


@router.get("/jobs/{job_id}/alarms")
def get_job_alarms(job_id: PathId, db: DbDep) -> dict[str, Any]:
    """The alarms a monitor job raised so far, oldest first."""
    _monitor_job(db, job_id, "raise alarms")
    rows = store.events_after(db, job_id, 0, limit=10000, kind="alarm")
    return {"job_id": job_id, "alarms": [json.loads(r["data"]) for r in rows]}


@router.post("/jobs/{job_id}/reoptimise", status_code=status.HTTP_202_ACCEPTED, dependencies=[WriteAuth])
def request_reoptimisation(job_id: PathId, db: DbDep) -> dict[str, Any]:
    """Ask a running monitor job to re-optimise with its corrected model (warm start), at its next step."""
    job = _monitor_job(db, job_id, "can be re-optimised (POST /jobs/{id}/reoptimise)")
    if job["status"] in store.TERMINAL:
        message = (
            f"job {job_id} has ended ({job['status']}); only a queued or running monitor job can be"
            " re-optimised: start a new monitor job (POST /jobs, kind monitor)"
        )
        raise ApiError(409, message, [("job_id", message)])
    seq = store.append_event(db, job_id, "request", {"action": "reoptimise"})
    return {"job_id": job_id, "requested": "reoptimise", "seq": seq}


def _warmup(spec: dict[str, Any], command_dict: dict[str, Any] | None, hours: float) -> dict[str, Any]:
    """The warm-up view of one cycle of the job's task: the task's own (``None``) or an exported command."""
    import numpy as np

    from thermopt_core.cell import CellSettings, CycleCommand, SimulatedCell, load_task
    from thermopt_core.monitor import warmup_view
    from thermopt_core.thermal.defaults import default_identification_report
    from thermopt_core.thermal.model import ThermalModel
    from thermopt_core.thermal.transient import transient_of
    from thermopt_core.thermal.transient_defaults import default_transient_model

    task = load_task(spec["task"])
    thermal = ThermalModel.from_dict(spec["thermal_model"])
    if spec.get("t_max_c") is not None:
        thermal = thermal.with_limits(t_max_c=spec["t_max_c"])
    transient = transient_of(thermal) or default_transient_model()
    sigma = np.asarray(default_identification_report()["sigma_k"], dtype=float)
    if sigma.size != thermal.n_points:
        sigma = np.full(thermal.n_points, float(np.max(sigma)))
    cell = SimulatedCell(task, thermal_model=thermal, settings=CellSettings(noise=False, plc_jitter=False))
    command = None if command_dict is None else CycleCommand.model_validate(command_dict)
    m = cell.execute(command)
    return warmup_view(thermal, transient, m.t, m.torque, m.qd, sigma, hours=hours, step_s=120.0) | {
        "cycle_time_s": m.cycle_time_s
    }


@router.get("/jobs/{job_id}/warmup")
def get_job_warmup(job_id: PathId, db: DbDep, hours: float = 8.0) -> dict[str, Any]:
    """Predicted warm-up from cold per point over ``hours`` for the task's nominal cycle and, for a finished
    optimisation, its optimised cycle: temperatures, 95 % band, T_max, time to within 1 K, time constants."""
    if not (0 < hours <= 24):
        raise _unprocessable("query.hours", f"must lie in (0, 24] h, got {hours}")
    job = store.get_job(db, job_id)
    if job["kind"] not in ("optimisation", "monitor"):
        raise ApiError(
            409, f"job {job_id} is an {job['kind']} job: no cycle to warm up", [("job_id", job["kind"])]
        )
    spec = job["spec"]
    out: dict[str, Any] = {"job_id": job_id, "nominal": _warmup(spec, None, hours), "optimized": None}
    command = None
    if job["kind"] == "optimisation" and job["result"] is not None and has_answer(job["result"]):
        command = job["result"]["command"]
    elif job["kind"] == "monitor" and spec.get("settings"):
        command = spec["settings"]["result"]["command"]
    if command is not None:
        out["optimized"] = _warmup(spec, command, hours)
    return out


@router.get("/thermal-models/{thermal_model_id}/transient", tags=["thermal models"])
def get_thermal_model_transient(thermal_model_id: PathId, db: DbDep) -> dict[str, Any]:
    """The model's transient part (time constants per point with 95 % intervals, mode weights): the one
    stored with it, else the default Rx90 transient model, said so in ``source``."""
    from thermopt_core.thermal.model import ThermalModel
    from thermopt_core.thermal.transient import transient_of
    from thermopt_core.thermal.transient_defaults import default_transient_model

    row = mstore.get_thermal_model(db, thermal_model_id)
    model = ThermalModel.from_dict(row["model"])
    tm = transient_of(model)
    source = "stored with the model"
    if tm is None:
        tm = default_transient_model()
        source = "the default Rx90 transient model (thermal/data/rx90_default_transient.json)"
    if tm.n_points != model.n_points:
        raise ApiError(
            409, f"model {thermal_model_id} has {model.n_points} points, no transient model fits", []
        )
    return {
        "thermal_model_id": thermal_model_id,
        "source": source,
        "point_names": list(model.point_names),
        "time_constants_h": (tm.tau_s / 3600).tolist(),
        "time_constants_ci95_h": (tm.tau_ci95_s / 3600).tolist(),
        "weights": tm.weights.tolist(),
        "rms_k": tm.rms_k.tolist(),
    }
