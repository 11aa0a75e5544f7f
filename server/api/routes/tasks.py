"""Tasks: create, read, update, delete, validate (thermopt_core's task JSON, docs/tasks.md)."""

from __future__ import annotations

import re
from typing import Annotated, Any

from fastapi import APIRouter, Body, Header, Request, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response

from thermopt_core.cell import CycleCommand, Task, TaskError, load_task
from thermopt_core.errors import ThermoptError
from thermopt_core.optimize.problems import BangZeroBangTuning
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model

from ...schemas.common import FieldProblem, Problem
from ...schemas.tasks import TaskPublic, TaskValidation
from ...store import tasks as store
from ..deps import PathId, StoreDep, WriteAuth
from ..errors import ApiError, problem
from ..strict_json import StrictJsonRoute

router = APIRouter(prefix="/tasks", tags=["tasks"], route_class=StrictJsonRoute)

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
    if task is not None and task.name != task.name.strip():
        # names are compared without it (store.name_key): "simple " would be "simple" to a reader
        problems = [("body.name", f"{task.name!r} starts or ends with whitespace; a task name cannot")]
    if problems:
        raise ApiError(422, "; ".join(f"{f}: {m}" for f, m in problems), problems)
    return task.model_dump(mode="json")


_ENTITY_TAG = re.compile(r'^(\*|(W/)?"[\x21\x23-\x7e]*")$')
IfMatch = Annotated[
    str | None,
    Header(
        max_length=1000,
        description='write only if the task\'s ETag (its revision, e.g. "3") is one of these; '
        "otherwise 412. Without it the last writer wins.",
    ),
]


def _if_match(value: str | None) -> list[str] | None:
    """The entity tags of an ``If-Match`` header (RFC 9110 §13.1.1), or a 422 naming the header."""
    if value is None:
        return None
    tags = [t.strip() for t in value.split(",") if t.strip()]
    if not tags or not all(_ENTITY_TAG.match(t) for t in tags):
        message = f'expected * or quoted entity tags such as "3" (a task\'s ETag), got {value!r}'
        raise ApiError(422, f"header.If-Match: {message}", [("header.If-Match", message)])
    return tags


def _with_etag(response: Response, row: dict[str, Any]) -> TaskPublic:
    response.headers["ETag"] = store.etag(row["revision"])
    return _public(row)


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


_ETAG_HEADER = {
    "ETag": {"description": 'the task\'s revision as an entity tag, e.g. "3"', "schema": {"type": "string"}}
}
_STALE = {
    "model": Problem,
    "content": {"application/problem+json": {}},
    "description": "If-Match names another revision than the task's (ETag has the current one)",
}


@router.get("/{task_id}", responses={200: {"headers": _ETAG_HEADER}})
async def get_task(task_id: PathId, store_: StoreDep, response: Response) -> TaskPublic:
    return await store_.run(lambda db: _with_etag(response, store.get_task(db, task_id)))


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    dependencies=[WriteAuth],
    responses={201: {"headers": _ETAG_HEADER}},
)
async def create_task(
    store_: StoreDep, response: Response, definition: dict[str, Any] = TaskBody
) -> TaskPublic:
    valid = await run_in_threadpool(_valid, definition)

    def write(db) -> TaskPublic:
        return _with_etag(response, store.get_task(db, store.create_task(db, valid)))

    return await store_.run(write)


@router.put(
    "/{task_id}",
    dependencies=[WriteAuth],
    responses={200: {"headers": _ETAG_HEADER}, 412: _STALE},
)
async def update_task(
    task_id: PathId,
    store_: StoreDep,
    response: Response,
    if_match: IfMatch = None,
    definition: dict[str, Any] = TaskBody,
) -> TaskPublic:
    """Replace the task's definition; its revision goes up by one.

    With ``If-Match`` (the ``ETag`` of a GET), a task changed since is not overwritten: 412.
    """
    tags = _if_match(if_match)
    current = await store_.run(store.get_task, task_id)  # an unknown id is a 404 before the body's 422
    if not current["builtin"]:  # (a built-in task is a 409 whatever the revision)
        store.check_revision(current, tags)  # a stale If-Match fails before the validation's work
    valid = await run_in_threadpool(_valid, definition)

    # the write, its precondition and the read-back in one transaction: the answer is this write's
    return await store_.run(lambda db: _with_etag(response, store.update_task(db, task_id, valid, tags)))


@router.delete(
    "/{task_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    dependencies=[WriteAuth],
    responses={412: _STALE},
)
async def delete_task(task_id: PathId, store_: StoreDep, if_match: IfMatch = None) -> Response:
    """Delete the task (the jobs that ran it keep their copy).

    With ``If-Match`` (the ``ETag`` of a GET), a task changed since is not deleted: 412.
    """
    tags = _if_match(if_match)
    # the precondition and the delete in one transaction: no PUT can come between them
    await store_.run(store.delete_task, task_id, tags)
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
