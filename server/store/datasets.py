"""Measured identification datasets (thermopt_core.thermal.ThermalDataset JSON), kept as imported."""

from __future__ import annotations

import json
from typing import Any

import sqlite_utils

from .errors import NotFound
from .transactions import utc_now, write_transaction

__all__ = ["DATA_CHUNK", "add_dataset", "data_size", "get_dataset", "list_datasets", "read_data_chunk"]

DATA_CHUNK = 1 << 20  # a stored dataset is read and sent 1 MiB at a time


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


def data_size(db: sqlite_utils.Database, dataset_id: int) -> int:
    """Bytes of a dataset's stored JSON (UTF-8)."""
    row = db.execute("SELECT length(CAST(data AS BLOB)) FROM datasets WHERE id = ?", [dataset_id]).fetchone()
    if row is None:
        raise NotFound(f"dataset {dataset_id} not found; GET /api/v1/datasets lists them", field="dataset_id")
    return int(row[0])


def read_data_chunk(db: sqlite_utils.Database, dataset_id: int, offset: int, size: int = DATA_CHUNK) -> bytes:
    """``size`` bytes of a dataset's stored JSON from ``offset`` (incremental blob I/O: the value is
    never loaded whole)."""
    with db.conn.blobopen("datasets", "data", dataset_id, readonly=True) as blob:
        blob.seek(offset)
        return blob.read(size)
