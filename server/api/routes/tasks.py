"""Tasks: create, read, update, delete, validate (thermopt_core's task JSON, docs/tasks.md)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Body, Request, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response

from thermopt_core.cell import CycleCommand, Task, TaskError, load_task
from thermopt_core.errors import ThermoptError
from thermopt_core.optimize.problems import BangZeroBangTuning
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model

from ...schemas.common import FieldProblem
from ...schemas.tasks import TaskPublic, TaskValidation
from ...store import tasks as store
from ..deps import PathId, StoreDep, WriteAuth
from ..errors import ApiError, problem

router = APIRouter(prefix="/tasks", tags=["tasks"])

TaskBody = Body(
    description="a task: name, poses, start and the cycle of motions, pauses, PLC waits and gripper actions",
    examples=[
        {
            "name": "axis1",
            "start": [-2.0, 0, 0, 0, 0, 0],
            "cycle": [
                {"kind": "motion", "name": "out", "target": [2.0, 0, 0, 0, 0, 0]},
                {"kind": "motion", "name": "back", "target": [-2.0, 0, 0, 0, 0, 0]},
            ],
        }
    ],
)


def check_task(definition: Any) -> tuple[Task | None, list[tuple[str, str]]]:
    """The task, or the problems that stop it (schema, references, joint ranges along the paths)."""
    if not isinstance(definition, dict):
        return None, [("body", "expected a task object")]
    try:
        task = load_task(definition)
        task.resolve(default_rx90())
    except TaskError as exc:
        return None, [(f"body.{f}" if f != "task" else "body", m) for f, m in exc.problems]
    except ThermoptError as exc:  # a path the planner cannot describe (geometry, limits)
        return None, [("body.cycle", str(exc))]
    return task, []


def _public(r: dict[str, Any]) -> TaskPublic:
    motions = sum(1 for s in r["definition"].get("cycle", []) if s.get("kind", "motion") == "motion")
    return TaskPublic(**{k: r[k] for k in TaskPublic.model_fields if k != "motions"}, motions=motions)


def _valid(definition: Any) -> dict[str, Any]:
    task, problems = check_task(definition)
    if task is None:
        raise ApiError(422, "; ".join(f"{f}: {m}" for f, m in problems), problems)
    return task.model_dump(mode="json")


@router.get("")
async def list_tasks(store_: StoreDep) -> list[TaskPublic]:
    return await store_.run(lambda db: [_public(r) for r in store.list_tasks(db)])


@router.api_route(
    "/validate", methods=["GET", "PUT", "PATCH", "DELETE"], include_in_schema=False, name="validate_other"
)
def validate_wrong_method(request: Request) -> Response:
    """``/tasks/validate`` is not a task id: other methods than POST are a 405, not a 422."""
    return problem(
        405,
        f"{request.method} is not allowed on {request.url.path}; use POST",
        request,
        headers={"Allow": "POST"},
    )


@router.get("/{task_id}")
async def get_task(task_id: PathId, store_: StoreDep) -> TaskPublic:
    return await store_.run(lambda db: _public(store.get_task(db, task_id)))


@router.post("", status_code=status.HTTP_201_CREATED, dependencies=[WriteAuth])
async def create_task(store_: StoreDep, definition: dict[str, Any] = TaskBody) -> TaskPublic:
    valid = await run_in_threadpool(_valid, definition)

    def write(db) -> TaskPublic:
        return _public(store.get_task(db, store.create_task(db, valid)))

    return await store_.run(write)


@router.put("/{task_id}", dependencies=[WriteAuth])
async def update_task(task_id: PathId, store_: StoreDep, definition: dict[str, Any] = TaskBody) -> TaskPublic:
    await store_.run(store.get_task, task_id)  # an unknown id is a 404 before the body's 422
    valid = await run_in_threadpool(_valid, definition)

    def write(db) -> TaskPublic:
        store.update_task(db, task_id, valid)
        return _public(store.get_task(db, task_id))

    return await store_.run(write)


@router.delete("/{task_id}", status_code=status.HTTP_204_NO_CONTENT, dependencies=[WriteAuth])
async def delete_task(task_id: PathId, store_: StoreDep) -> Response:
    await store_.run(store.delete_task, task_id)
    return Response(status_code=204)


def _validation(definition: Any) -> TaskValidation:
    task, problems = check_task(definition)
    if task is None:
        return TaskValidation(valid=False, problems=[FieldProblem(field=f, message=m) for f, m in problems])
    problem_ = BangZeroBangTuning(task, default_rx90(), default_thermal_model())
    t_c = problem_.predict_command(CycleCommand.nominal()).cycle_time_s
    return TaskValidation(valid=True, problems=[], motions=len(task.motions), nominal_cycle_time_s=t_c)


@router.post("/validate", dependencies=[WriteAuth])
async def validate_task(definition: dict[str, Any] = TaskBody) -> TaskValidation:
    """Check a task without storing it; with the nominal cycle time the planner predicts.

    It computes (the nominal cycle), so with THERMOPT_API_TOKEN set it needs the token like a write.
    """
    return await run_in_threadpool(_validation, definition)
