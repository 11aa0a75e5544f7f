"""Measured identification datasets (thermopt_core.thermal.ThermalDataset JSON), kept as imported."""

from __future__ import annotations

import json
import sqlite3
from typing import Any

import sqlite_utils

from .errors import NotFound
from .transactions import utc_now, write_transaction

__all__ = ["DATA_CHUNK", "add_dataset", "get_dataset", "list_datasets", "read_data"]

DATA_CHUNK = 1 << 18  # a stored dataset is sent 256 kiB at a time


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


_LISTED = "id, name, runs, points, created_at"  # never the data


def list_datasets(db: sqlite_utils.Database) -> list[dict[str, Any]]:
    return [_row(r, False) for r in db["datasets"].rows_where(select=_LISTED, order_by="id")]


def get_dataset(db: sqlite_utils.Database, dataset_id: int, full: bool = True) -> dict[str, Any]:
    select = _LISTED + (", data" if full else "")
    rows = list(db["datasets"].rows_where("id = ?", [dataset_id], select=select))
    if not rows:
        raise NotFound(f"dataset {dataset_id} not found; GET /api/v1/datasets lists them", field="dataset_id")
    return _row(rows[0], full)


def read_data(db: sqlite_utils.Database, dataset_id: int) -> bytes:
    """A dataset's stored JSON as UTF-8 bytes, read by incremental blob I/O in one pass (no parse,
    no text copy); the route streams it out in ``DATA_CHUNK`` slices."""
    try:
        with db.conn.blobopen("datasets", "data", dataset_id, readonly=True) as blob:
            return blob.read()
    except sqlite3.OperationalError:
        if db.execute("SELECT 1 FROM datasets WHERE id = ?", [dataset_id]).fetchone() is None:
            raise NotFound(
                f"dataset {dataset_id} not found; GET /api/v1/datasets lists them", field="dataset_id"
            ) from None
        raise
