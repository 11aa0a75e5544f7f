"""Robots: the arm a cell runs, its URDF (the same file the dynamics load) and its parameters."""

from __future__ import annotations

import json
from typing import Any

import sqlite_utils

from .errors import NotFound
from .transactions import utc_now

__all__ = ["list_robots", "get_robot", "put_robot"]


def _row(r: dict[str, Any]) -> dict[str, Any]:
    return {**r, "parameters": json.loads(r["parameters"] or "{}")}


_LISTED = "id, name, description, parameters, created_at"  # not the URDF


def list_robots(db: sqlite_utils.Database) -> list[dict[str, Any]]:
    return [_row(r) for r in db["robots"].rows_where(select=_LISTED, order_by="id")]


def get_robot(db: sqlite_utils.Database, robot_id: str, urdf: bool = False) -> dict[str, Any]:
    rows = list(db["robots"].rows_where("id = ?", [robot_id], select="*" if urdf else _LISTED))
    if not rows:
        raise NotFound(f"robot {robot_id!r} not found; GET /api/v1/robots lists them", field="robot_id")
    return _row(rows[0])


def put_robot(
    db: sqlite_utils.Database, robot_id: str, name: str, description: str, urdf: str, parameters: dict
) -> None:
    db["robots"].upsert(
        {
            "id": robot_id,
            "name": name,
            "description": description,
            "urdf": urdf,
            "parameters": json.dumps(parameters),
            "created_at": utc_now(),
        },
        pk="id",
    )
