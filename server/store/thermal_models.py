"""Thermal models, versioned by name: every identification adds a version, nothing is overwritten."""

from __future__ import annotations

import json
import math
from typing import Any

import sqlite_utils

from .errors import NotFound, Superseded
from .transactions import utc_now, write_transaction

__all__ = [
    "DEFAULT_MIN_R2",
    "add_thermal_model",
    "get_thermal_model",
    "latest_thermal_model",
    "list_thermal_models",
    "poor_fit",
]


def _row(r: dict[str, Any], full: bool) -> dict[str, Any]:
    out = {
        "id": r["id"],
        "name": r["name"],
        "version": r["version"],
        "robot_id": r["robot_id"],
        "provenance": json.loads(r["provenance"] or "{}"),
        "source_job_id": r["source_job_id"],
        "created_at": r["created_at"],
        "has_report": bool(r["has_report"]),
        "model": json.loads(r["model"]),
    }
    if full:
        out["report"] = None if r["report"] is None else json.loads(r["report"])
    return out


def add_thermal_model(
    db: sqlite_utils.Database,
    name: str,
    robot_id: str,
    model: dict[str, Any],
    report: dict[str, Any] | None = None,
    source_job_id: int | None = None,
    hold: tuple[int, int] | None = None,
) -> int:
    """Store ``model`` (ThermalModel.to_dict()) as the next version of ``name``; returns its id.

    ``hold`` = (job id, attempt): only while that job is still at that attempt (a worker's lease).
    """
    with write_transaction(db):
        if hold is not None:
            (attempt,) = db.execute("SELECT attempt FROM jobs WHERE id = ?", [hold[0]]).fetchone()
            if attempt != hold[1]:
                raise Superseded(f"job {hold[0]} is at attempt {attempt}, this worker holds {hold[1]}")
        (last,) = db.execute(
            "SELECT COALESCE(MAX(version), 0) FROM thermal_models WHERE name = ?", [name]
        ).fetchone()
        cur = db.execute(
            "INSERT INTO thermal_models (name, version, robot_id, model, report, provenance, source_job_id,"
            " created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            [
                name,
                last + 1,
                robot_id,
                json.dumps(model, allow_nan=False),
                None if report is None else json.dumps(report, allow_nan=False),
                json.dumps(model.get("provenance", {})),
                source_job_id,
                utc_now(),
            ],
        )
        return int(cur.lastrowid)


# The list reads the models (a few kB each), never the identification reports.
_LISTED = (
    "id, name, version, robot_id, model, provenance, source_job_id, created_at,"
    " report IS NOT NULL AS has_report"
)
_FULL = _LISTED + ", report"


def list_thermal_models(db: sqlite_utils.Database) -> list[dict[str, Any]]:
    return [_row(r, False) for r in db["thermal_models"].rows_where(select=_LISTED, order_by="id")]


def get_thermal_model(db: sqlite_utils.Database, model_id: int) -> dict[str, Any]:
    rows = list(db["thermal_models"].rows_where("id = ?", [model_id], select=_FULL))
    if not rows:
        raise NotFound(
            f"thermal model {model_id} not found; GET /api/v1/thermal-models lists them",
            field="thermal_model_id",
        )
    return _row(rows[0], True)


# A model becomes the jobs' default only if its identification explains at least this share of
# the rises' variance at every point (R²): a campaign with an outlier run (review 16: 900 °C in one
# run, R² 0.10 at J2) is stored, but a job must name it to use it.
DEFAULT_MIN_R2 = 0.9


def poor_fit(report: dict[str, Any] | None, model: dict[str, Any]) -> str | None:
    """Why a model (its JSON ``model``) keeps from being the default, or None: the R² per point of its
    identification ``report``, or the ``fit_r2`` its provenance carries (an identified model's file
    has it: an export re-imported elsewhere keeps it), below :data:`DEFAULT_MIN_R2` somewhere."""
    values = (report or {}).get("r2")
    if values is None:
        values = model.get("provenance", {}).get("fit_r2")
    if not isinstance(values, list) or not values:
        return None  # imported without a fit record (checked for plausibility), or the shipped one
    # a missing or non-numeric R² counts as the worst
    r2 = [
        v if isinstance(v, int | float) and not isinstance(v, bool) and v == v else -math.inf for v in values
    ]
    worst = min(range(len(r2)), key=r2.__getitem__)
    if r2[worst] >= DEFAULT_MIN_R2:
        return None
    names = model.get("point_names") or []
    point = names[worst] if worst < len(names) else f"point {worst + 1}"
    return f"R² {r2[worst]:.3g} at {point} (below {DEFAULT_MIN_R2:g})"


def latest_thermal_model(db: sqlite_utils.Database) -> dict[str, Any]:
    """The newest model whose fit is not poor (:func:`poor_fit`): the one a job uses unless it names
    another."""
    skipped = []
    for r in db["thermal_models"].rows_where(select=_FULL, order_by="id desc"):
        row = _row(r, True)
        why = poor_fit(row["report"], row["model"])
        if why is None:
            return row
        skipped.append(f"{row['id']} ({why})")
    if not skipped:
        raise NotFound("no thermal model stored; identify or import one first", field="thermal_model_id")
    raise NotFound(
        "no stored thermal model fits well enough to be the default: "
        + ", ".join(skipped)
        + "; name one with thermal_model_id, or identify from better data",
        field="thermal_model_id",
    )
