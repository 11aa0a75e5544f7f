"""Tasks: the cycle a cell repeats (thermopt_core.cell.Task JSON); built-in ones are read-only.

Names are unique ignoring case and surrounding whitespace (``Simple`` and ``simple `` collide with
``simple``); a write checks that, and an update its expected revision, in the transaction it writes in.
"""

from __future__ import annotations

import json
import sqlite3
from typing import Any

import sqlite_utils

from .errors import Conflict, NotFound, PreconditionFailed
from .transactions import utc_now, write_transaction

__all__ = [
    "check_revision",
    "create_task",
    "delete_task",
    "etag",
    "get_task",
    "list_tasks",
    "name_key",
    "update_task",
]


def _row(r: dict[str, Any]) -> dict[str, Any]:
    return {**r, "builtin": bool(r["builtin"]), "definition": json.loads(r["definition"])}


def etag(revision: int) -> str:
    """The task's entity tag (HTTP ``ETag`` / ``If-Match``): its revision, quoted."""
    return f'"{int(revision)}"'


def name_key(name: str) -> str:
    """What two task names are compared by: no surrounding whitespace, case folded."""
    return name.strip().casefold()


def list_tasks(db: sqlite_utils.Database) -> list[dict[str, Any]]:
    return [_row(r) for r in db["tasks"].rows_where(order_by="id")]


def get_task(db: sqlite_utils.Database, task_id: int) -> dict[str, Any]:
    rows = list(db["tasks"].rows_where("id = ?", [task_id]))
    if not rows:
        raise NotFound(f"task {task_id} not found; GET /api/v1/tasks lists them", field="task_id")
    return _row(rows[0])


def _check_name(db: sqlite_utils.Database, name: str, task_id: int | None, advice: str) -> None:
    """A Conflict when another task's name equals ``name`` ignoring case and surrounding whitespace."""
    key = name_key(name)
    for other_id, other in db.execute("SELECT id, name FROM tasks WHERE id IS NOT ?", [task_id]).fetchall():
        if other == name:
            raise Conflict(f"a task named {name!r} exists (task {other_id}); {advice}", field="name")
        if name_key(other) == key:
            raise Conflict(
                f"the name {name!r} collides with task {other_id} ({other!r}): task names are compared"
                f" ignoring case and surrounding whitespace; {advice}",
                field="name",
            )


def create_task(db: sqlite_utils.Database, definition: dict[str, Any], builtin: bool = False) -> int:
    now = utc_now()
    advice = "choose another name or update that task"
    try:
        with write_transaction(db):
            _check_name(db, definition["name"], None, advice)
            cur = db.execute(
                "INSERT INTO tasks (name, definition, builtin, revision, created_at, updated_at)"
                " VALUES (?, ?, ?, 1, ?, ?)",
                [definition["name"], json.dumps(definition, allow_nan=False), int(builtin), now, now],
            )
            return int(cur.lastrowid)
    except sqlite3.IntegrityError:
        raise Conflict(f"a task named {definition['name']!r} exists; {advice}", field="name") from None


def _editable(db: sqlite_utils.Database, task_id: int) -> dict[str, Any]:
    row = get_task(db, task_id)
    if row["builtin"]:
        raise Conflict(
            f"task {task_id} ({row['name']}) is built in and read-only; create a copy under another name",
            field="task_id",
        )
    return row


def check_revision(row: dict[str, Any], if_match: list[str] | None, deleting: bool = False) -> None:
    """PreconditionFailed unless the task's ETag is one of ``if_match`` (None: no condition; ``*``: any)."""
    if if_match is None or "*" in if_match or etag(row["revision"]) in if_match:
        return
    current = etag(row["revision"])
    then = (
        "check it is still the task to delete, and retry with"
        if deleting
        else "re-apply your change and retry with"
    )
    raise PreconditionFailed(
        f"Task {row['id']} is at revision {row['revision']} (ETag {current}), not {', '.join(if_match)}"
        f" (If-Match): it changed since you read it, so it was not {'deleted' if deleting else 'changed'};"
        f" GET it, {then} If-Match: {current}.",
        field="header.If-Match",
        etag=current,
    )


def update_task(
    db: sqlite_utils.Database, task_id: int, definition: dict[str, Any], if_match: list[str] | None = None
) -> dict[str, Any]:
    """Replace the task's definition and return the row as written (one transaction: no other
    writer's update can come between the write and the read-back).

    ``if_match``: entity tags (``"3"``) one of which must be the task's current one, else
    :class:`PreconditionFailed`; None writes whatever the revision (the last writer wins).
    """
    advice = "choose another name"
    try:
        with write_transaction(db):
            check_revision(_editable(db, task_id), if_match)
            _check_name(db, definition["name"], task_id, advice)
            db.execute(
                "UPDATE tasks SET name = ?, definition = ?, revision = revision + 1, updated_at = ?"
                " WHERE id = ?",
                [definition["name"], json.dumps(definition, allow_nan=False), utc_now(), task_id],
            )
            return get_task(db, task_id)
    except sqlite3.IntegrityError:
        raise Conflict(f"a task named {definition['name']!r} exists; {advice}", field="name") from None


def delete_task(db: sqlite_utils.Database, task_id: int, if_match: list[str] | None = None) -> None:
    """Jobs keep the copy of the task they ran, so deleting a task loses no job's history.

    ``if_match`` as in :func:`update_task`: a task changed since the client read it is not deleted.
    """
    with write_transaction(db):
        check_revision(_editable(db, task_id), if_match, deleting=True)
        db.execute("DELETE FROM tasks WHERE id = ?", [task_id])
