"""The schema, as sqlite-utils migrations applied in order at start-up (never edit an applied one)."""

from __future__ import annotations

import sqlite_utils
from sqlite_utils.migrations import Migrations

__all__ = ["MIGRATIONS", "migrate"]

MIGRATIONS = Migrations("thermopt")


@MIGRATIONS()
def m001_initial(db: sqlite_utils.Database) -> None:
    db["robots"].create(
        {"id": str, "name": str, "description": str, "urdf": str, "parameters": str, "created_at": str},
        pk="id",
    )
    db["thermal_models"].create(
        {
            "id": int,
            "name": str,
            "version": int,
            "robot_id": str,
            "model": str,  # ThermalModel.to_json()
            "report": str,  # IdentificationReport.to_dict() as JSON, or NULL for an imported model
            "provenance": str,
            "source_job_id": int,
            "created_at": str,
        },
        pk="id",
        foreign_keys=[("robot_id", "robots", "id")],
        not_null={"name", "version", "robot_id", "model", "created_at"},
    )
    db["thermal_models"].create_index(["name", "version"], unique=True)
    db["tasks"].create(
        {
            "id": int,
            "name": str,
            "definition": str,  # the task JSON (thermopt_core.cell.Task)
            "builtin": int,
            "revision": int,
            "created_at": str,
            "updated_at": str,
        },
        pk="id",
        not_null={"name", "definition", "builtin", "revision"},
    )
    db["tasks"].create_index(["name"], unique=True)
    db["datasets"].create(
        {"id": int, "name": str, "runs": int, "points": int, "data": str, "created_at": str},
        pk="id",
        not_null={"name", "data"},
    )
    db["jobs"].create(
        {
            "id": int,
            "kind": str,  # identification | optimisation
            "status": str,  # queued | running | succeeded | failed | cancelled | interrupted
            "spec": str,
            "label": str,
            "created_at": str,
            "started_at": str,
            "finished_at": str,
            "updated_at": str,
            "attempt": int,  # bumped at every (re)start; a worker only writes while it holds it
            "cancel_requested": int,
            "idempotency_key": str,
            "request_hash": str,
            "progress": float,
            "cycles": int,
            "error": str,
            "result": str,
            "worker_pid": int,
        },
        pk="id",
        not_null={"kind", "status", "spec", "created_at", "attempt", "cancel_requested"},
        defaults={"attempt": 0, "cancel_requested": 0, "cycles": 0, "progress": 0.0},
    )
    db["jobs"].create_index(["idempotency_key"], unique=True)
    db["jobs"].create_index(["status"])
    # The append-only event log: ``id`` orders all jobs (the multiplexed stream), ``seq`` one job's.
    db.execute(
        """CREATE TABLE events (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            job_id INTEGER NOT NULL REFERENCES jobs(id) ON DELETE CASCADE,
            seq INTEGER NOT NULL,
            kind TEXT NOT NULL,
            data TEXT NOT NULL,
            created_at TEXT NOT NULL,
            UNIQUE (job_id, seq)
        )"""
    )
    db["checkpoints"].create(
        {"job_id": int, "seq": int, "data": str, "updated_at": str},
        pk="job_id",
        foreign_keys=[("job_id", "jobs", "id")],
    )
    # Large per-job documents written when they change (the best cycle's traces, the nominal's).
    db["artifacts"].create(
        {"job_id": int, "name": str, "data": str, "updated_at": str},
        pk=("job_id", "name"),
        foreign_keys=[("job_id", "jobs", "id")],
    )
    # A job on an external cell: the optimiser's request for a cycle and the cell's measurement.
    db["cell_cycles"].create(
        {
            "job_id": int,
            "cycle_index": int,
            "command": str,
            "requested_at": str,
            "measurement": str,
            "measured_at": str,
        },
        pk=("job_id", "cycle_index"),
        foreign_keys=[("job_id", "jobs", "id")],
    )


@MIGRATIONS()
def m002_job_outcome(db: sqlite_utils.Database) -> None:
    """``jobs.outcome``: what a finished job came to (``server/store/outcome.py``), kept at its end so
    lists need not read results; the jobs finished before it get theirs from their result now."""
    import json

    from .outcome import outcome_of

    db["jobs"].add_column("outcome", str)
    rows = db.execute(
        "SELECT id, kind, status, result, error FROM jobs WHERE status IN"
        " ('succeeded', 'failed', 'cancelled', 'interrupted')"
    ).fetchall()
    for job_id, kind, status, result, error in rows:
        outcome = outcome_of(kind, status, None if result is None else json.loads(result), error)
        db.execute("UPDATE jobs SET outcome = ? WHERE id = ?", [json.dumps(outcome), job_id])


def migrate(db: sqlite_utils.Database) -> list[str]:
    """Apply the pending migrations; returns their names."""
    pending = [m.name for m in MIGRATIONS.pending(db)]
    MIGRATIONS.apply(db)
    return pending
