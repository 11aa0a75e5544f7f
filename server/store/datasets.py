"""Measured identification datasets (thermopt_core.thermal.ThermalDataset JSON), kept as imported."""

from __future__ import annotations

import json
from typing import Any

import sqlite_utils

from .errors import NotFound
from .transactions import utc_now, write_transaction

__all__ = ["add_dataset", "get_dataset", "list_datasets"]


def add_dataset(db: sqlite_utils.Database, name: str, data: dict[str, Any], runs: int, points: int) -> int:
    with write_transaction(db):
        cur = db.execute(
            "INSERT INTO datasets (name, runs, points, data, created_at) VALUES (?, ?, ?, ?, ?)",
            [name, runs, points, json.dumps(data, allow_nan=False), utc_now()],
        )
        return int(cur.lastrowid)


def _row(r: dict[str, Any], full: bool) -> dict[str, Any]:
    out = {k: r[k] for k in ("id", "name", "runs", "points", "created_at")}
    if full:
        out["data"] = json.loads(r["data"])
    return out


def list_datasets(db: sqlite_utils.Database) -> list[dict[str, Any]]:
    return [_row(r, False) for r in db["datasets"].rows_where(order_by="id")]


def get_dataset(db: sqlite_utils.Database, dataset_id: int, full: bool = True) -> dict[str, Any]:
    rows = list(db["datasets"].rows_where("id = ?", [dataset_id]))
    if not rows:
        raise NotFound(f"dataset {dataset_id} not found; GET /api/v1/datasets lists them", field="dataset_id")
    return _row(rows[0], full)
