"""Tasks: the cycle a cell repeats (thermopt_core.cell.Task JSON); built-in ones are read-only."""

from __future__ import annotations

import json
import sqlite3
from typing import Any

import sqlite_utils

from .errors import Conflict, NotFound
from .transactions import utc_now, write_transaction

__all__ = ["create_task", "delete_task", "get_task", "list_tasks", "update_task"]


def _row(r: dict[str, Any]) -> dict[str, Any]:
    return {**r, "builtin": bool(r["builtin"]), "definition": json.loads(r["definition"])}


def list_tasks(db: sqlite_utils.Database) -> list[dict[str, Any]]:
    return [_row(r) for r in db["tasks"].rows_where(order_by="id")]


def get_task(db: sqlite_utils.Database, task_id: int) -> dict[str, Any]:
    rows = list(db["tasks"].rows_where("id = ?", [task_id]))
    if not rows:
        raise NotFound(f"task {task_id} not found; GET /api/v1/tasks lists them", field="task_id")
    return _row(rows[0])


def create_task(db: sqlite_utils.Database, definition: dict[str, Any], builtin: bool = False) -> int:
    now = utc_now()
    try:
        with write_transaction(db):
            cur = db.execute(
                "INSERT INTO tasks (name, definition, builtin, revision, created_at, updated_at)"
                " VALUES (?, ?, ?, 1, ?, ?)",
                [definition["name"], json.dumps(definition, allow_nan=False), int(builtin), now, now],
            )
            return int(cur.lastrowid)
    except sqlite3.IntegrityError:
        raise Conflict(
            f"a task named {definition['name']!r} exists; choose another name or update that task",
            field="name",
        ) from None


def _editable(db: sqlite_utils.Database, task_id: int) -> dict[str, Any]:
    row = get_task(db, task_id)
    if row["builtin"]:
        raise Conflict(
            f"task {task_id} ({row['name']}) is built in and read-only; create a copy under another name",
            field="task_id",
        )
    return row


def update_task(db: sqlite_utils.Database, task_id: int, definition: dict[str, Any]) -> None:
    _editable(db, task_id)
    try:
        with write_transaction(db):
            db.execute(
                "UPDATE tasks SET name = ?, definition = ?, revision = revision + 1, updated_at = ?"
                " WHERE id = ?",
                [definition["name"], json.dumps(definition, allow_nan=False), utc_now(), task_id],
            )
    except sqlite3.IntegrityError:
        raise Conflict(
            f"a task named {definition['name']!r} exists; choose another name", field="name"
        ) from None


def delete_task(db: sqlite_utils.Database, task_id: int) -> None:
    """Jobs keep the copy of the task they ran, so deleting a task loses no job's history."""
    _editable(db, task_id)
    with write_transaction(db):
        db.execute("DELETE FROM tasks WHERE id = ?", [task_id])
