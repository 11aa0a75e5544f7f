"""Jobs and their append-only event logs.

Every change of a job's state is an event in the same transaction as the change, so the log is
the job's history: ``seq`` numbers one job's events 1, 2, 3, … without gaps, ``id`` orders all
jobs' events (the multiplexed stream). A worker writes only while it holds the job's current
``attempt``; a restarted job's stale worker is refused (:class:`Superseded`).
"""

from __future__ import annotations

import json
import sqlite3
from typing import Any

import sqlite_utils

from .errors import Conflict, NotFound, Superseded
from .outcome import outcome_of, public_outcome
from .transactions import utc_now, write_transaction

__all__ = [
    "TERMINAL",
    "append_event",
    "cancel_requested",
    "claim_job",
    "create_job",
    "events_after",
    "finish_job",
    "get_artifact",
    "get_checkpoint",
    "get_job",
    "last_event_id",
    "list_jobs",
    "queued_jobs",
    "record_cycle",
    "recover_interrupted",
    "requeue_after_death",
    "worker_deaths",
    "request_cancel",
    "set_worker_pid",
    "stream_after",
]

TERMINAL = frozenset({"succeeded", "failed", "cancelled", "interrupted"})


def _job(r: dict[str, Any]) -> dict[str, Any]:
    out = dict(r)
    out["spec"] = json.loads(r["spec"])
    out["result"] = None if r["result"] is None else json.loads(r["result"])
    out["cancel_requested"] = bool(r["cancel_requested"])
    out["outcome"] = public_outcome(out)
    return out


_COLUMNS = (
    "id, kind, status, {spec} AS spec, label, created_at, started_at, finished_at, updated_at, attempt, "
    "cancel_requested, idempotency_key, request_hash, progress, cycles, error, {result} AS result, "
    "worker_pid, outcome"
)
# What clients see of a spec: the request, without the copies of the task and model the job runs on.
_PUBLIC_SPEC = "json_remove(spec, '$.task', '$.thermal_model')"
_NAMES = [c.split(" AS ")[-1].strip() for c in _COLUMNS.split(", ")]


def get_job(db: sqlite_utils.Database, job_id: int, public: bool = False) -> dict[str, Any]:
    """One job; ``public``: its spec without the resolved copies (cheaper to read)."""
    cols = _COLUMNS.format(spec=_PUBLIC_SPEC if public else "spec", result="result")
    row = db.execute(f"SELECT {cols} FROM jobs WHERE id = ?", [job_id]).fetchone()
    if row is None:
        raise NotFound(f"job {job_id} not found; GET /api/v1/jobs lists them", field="job_id")
    return _job(dict(zip(_NAMES, row, strict=True))) | {"worker_deaths": worker_deaths(db, job_id)}


def list_jobs(
    db: sqlite_utils.Database,
    status: str | None = None,
    kind: str | None = None,
    limit: int = 50,
    offset: int = 0,
) -> tuple[list[dict[str, Any]], int]:
    where, args = [], []
    if status is not None:
        where.append("status = ?")
        args.append(status)
    if kind is not None:
        where.append("kind = ?")
        args.append(kind)
    clause = " AND ".join(where) or "1"
    (total,) = db.execute(f"SELECT COUNT(*) FROM jobs WHERE {clause}", args).fetchone()
    cols = _COLUMNS.format(spec=_PUBLIC_SPEC, result="NULL")
    rows = [
        dict(zip(_NAMES, r, strict=True))
        for r in db.execute(
            f"SELECT {cols} FROM jobs WHERE {clause} ORDER BY id DESC LIMIT ? OFFSET ?",
            [*args, limit, offset],
        ).fetchall()
    ]
    return [_job(r) | {"worker_deaths": worker_deaths(db, r["id"])} for r in rows], total


def _append(db: sqlite_utils.Database, job_id: int, kind: str, data: dict[str, Any]) -> int:
    (seq,) = db.execute("SELECT COALESCE(MAX(seq), 0) + 1 FROM events WHERE job_id = ?", [job_id]).fetchone()
    db.execute(
        "INSERT INTO events (job_id, seq, kind, data, created_at) VALUES (?, ?, ?, ?, ?)",
        [job_id, seq, kind, json.dumps(data, separators=(",", ":"), allow_nan=False), utc_now()],
    )
    return int(seq)


def _hold(db: sqlite_utils.Database, job_id: int, attempt: int | None) -> dict[str, Any]:
    row = db.execute("SELECT status, attempt, kind FROM jobs WHERE id = ?", [job_id]).fetchone()
    if row is None:
        raise NotFound(f"job {job_id} not found", field="job_id")
    if attempt is not None and row[1] != attempt:
        raise Superseded(f"job {job_id} is at attempt {row[1]}, this worker holds attempt {attempt}")
    return {"status": row[0], "attempt": row[1], "kind": row[2]}


def append_event(
    db: sqlite_utils.Database, job_id: int, kind: str, data: dict[str, Any], attempt: int | None = None
) -> int:
    """Append one event (``attempt``: only if the caller still holds the job); returns its seq.
    An event that states a ``progress`` (0–1: an identification's phases, a monitor's hours) sets
    the job's progress with it, in the same transaction; optimisations set theirs per cycle."""
    with write_transaction(db):
        _hold(db, job_id, attempt)
        seq = _append(db, job_id, kind, data)
        progress = data.get("progress") if isinstance(data, dict) else None
        if isinstance(progress, int | float) and not isinstance(progress, bool) and 0 <= progress <= 1:
            db.execute(
                "UPDATE jobs SET progress = ?, updated_at = ? WHERE id = ?",
                [float(progress), utc_now(), job_id],
            )
        return seq


def create_job(
    db: sqlite_utils.Database,
    kind: str,
    spec: dict[str, Any],
    label: str,
    idempotency_key: str | None = None,
    request_hash: str | None = None,
) -> tuple[int, bool]:
    """Queue a job; with an idempotency key already used for the same request, the existing job.

    Returns ``(job_id, created)``. A key reused for a different request is a :class:`Conflict`.
    """
    now = utc_now()
    with write_transaction(db):
        if idempotency_key is not None:
            row = db.execute(
                "SELECT id, request_hash FROM jobs WHERE idempotency_key = ?", [idempotency_key]
            ).fetchone()
            if row is not None:
                if row[1] != request_hash:
                    raise Conflict(
                        "Idempotency-Key: already used for a different request; use a new key per job",
                        field="Idempotency-Key",
                    )
                return int(row[0]), False
        try:
            cur = db.execute(
                "INSERT INTO jobs (kind, status, spec, label, created_at, updated_at, attempt, "
                "cancel_requested, idempotency_key, request_hash, progress, cycles) "
                "VALUES (?, 'queued', ?, ?, ?, ?, 0, 0, ?, ?, 0, 0)",
                [kind, json.dumps(spec, allow_nan=False), label, now, now, idempotency_key, request_hash],
            )
        except sqlite3.IntegrityError:  # pragma: no cover - the SELECT above holds the write lock
            raise Conflict(
                "Idempotency-Key: a concurrent request is using it", field="Idempotency-Key"
            ) from None
        job_id = int(cur.lastrowid)
        _append(db, job_id, "status", {"status": "queued", "reason": "created", "attempt": 0})
        return job_id, True


def claim_job(db: sqlite_utils.Database, job_id: int, reason: str = "started") -> int | None:
    """queued → running with a new attempt (the runner, before it spawns the worker); the attempt."""
    with write_transaction(db):
        row = db.execute("SELECT status, attempt FROM jobs WHERE id = ?", [job_id]).fetchone()
        if row is None or row[0] != "queued":
            return None
        attempt = row[1] + 1
        now = utc_now()
        db.execute(
            "UPDATE jobs SET status = 'running', attempt = ?, started_at = COALESCE(started_at, ?),"
            " updated_at = ? WHERE id = ?",
            [attempt, now, now, job_id],
        )
        _append(db, job_id, "status", {"status": "running", "reason": reason, "attempt": attempt})
        return attempt


def set_worker_pid(db: sqlite_utils.Database, job_id: int, pid: int | None) -> None:
    with write_transaction(db):
        db.execute("UPDATE jobs SET worker_pid = ? WHERE id = ?", [pid, job_id])


def record_cycle(
    db: sqlite_utils.Database,
    job_id: int,
    attempt: int,
    kind: str,
    data: dict[str, Any],
    checkpoint: dict[str, Any] | None,
    progress: float,
    cycles: int,
    artifacts: dict[str, Any] | None = None,
) -> int:
    """One cycle: its event, the checkpoint after it, the progress, in one transaction; its seq."""
    with write_transaction(db):
        _hold(db, job_id, attempt)
        seq = _append(db, job_id, kind, data)
        now = utc_now()
        if checkpoint is not None:
            db.execute(
                "INSERT INTO checkpoints (job_id, seq, data, updated_at) VALUES (?, ?, ?, ?)"
                " ON CONFLICT(job_id) DO UPDATE SET seq = excluded.seq, data = excluded.data,"
                " updated_at = excluded.updated_at",
                [job_id, seq, json.dumps(checkpoint, allow_nan=False), now],
            )
        for name, value in (artifacts or {}).items():
            _put_artifact(db, job_id, name, value, now)
        db.execute(
            "UPDATE jobs SET progress = ?, cycles = ?, updated_at = ? WHERE id = ?",
            [progress, cycles, now, job_id],
        )
        return seq


def _put_artifact(db: sqlite_utils.Database, job_id: int, name: str, value: Any, now: str) -> None:
    db.execute(
        "INSERT INTO artifacts (job_id, name, data, updated_at) VALUES (?, ?, ?, ?)"
        " ON CONFLICT(job_id, name) DO UPDATE SET data = excluded.data, updated_at = excluded.updated_at",
        [job_id, name, value if isinstance(value, str) else json.dumps(value), now],
    )


def get_artifact(db: sqlite_utils.Database, job_id: int, name: str) -> str | None:
    row = db.execute("SELECT data FROM artifacts WHERE job_id = ? AND name = ?", [job_id, name]).fetchone()
    return None if row is None else row[0]


def get_checkpoint(db: sqlite_utils.Database, job_id: int) -> tuple[int, dict[str, Any]] | None:
    row = db.execute("SELECT seq, data FROM checkpoints WHERE job_id = ?", [job_id]).fetchone()
    return None if row is None else (int(row[0]), json.loads(row[1]))


def finish_job(
    db: sqlite_utils.Database,
    job_id: int,
    attempt: int | None,
    status: str,
    reason: str,
    result: dict[str, Any] | None = None,
    error: str | None = None,
    artifacts: dict[str, Any] | None = None,
) -> int:
    """running → a terminal status, with the result; the status event last in the log."""
    assert status in TERMINAL
    with write_transaction(db):
        held = _hold(db, job_id, attempt)
        if held["status"] in TERMINAL:
            raise Conflict(f"job {job_id} is already {held['status']}", field="job_id")
        now = utc_now()
        for name, value in (artifacts or {}).items():
            _put_artifact(db, job_id, name, value, now)
        if result is None:  # an earlier attempt's result stands (COALESCE below)
            row = db.execute("SELECT result FROM jobs WHERE id = ?", [job_id]).fetchone()
            kept = None if row is None or row[0] is None else json.loads(row[0])
        outcome = outcome_of(held["kind"], status, result if result is not None else kept, error, reason)
        db.execute(
            "UPDATE jobs SET status = ?, finished_at = ?, updated_at = ?, result = COALESCE(?, result),"
            " error = ?, worker_pid = NULL, progress = CASE WHEN ? = 'succeeded' THEN 1.0 ELSE progress END,"
            " outcome = ? WHERE id = ?",
            [
                status,
                now,
                now,
                None if result is None else json.dumps(result),
                error,
                status,
                json.dumps(outcome),
                job_id,
            ],
        )
        return _append(
            db,
            job_id,
            "status",
            {
                "status": status,
                "reason": reason,
                "attempt": held["attempt"],
                "error": error,
                "outcome": outcome,
            },
        )


def request_cancel(db: sqlite_utils.Database, job_id: int) -> dict[str, Any]:
    """Cancel: a queued job at once; a running one at its next cycle (its worker sees the flag)."""
    with write_transaction(db):
        held = _hold(db, job_id, None)
        if held["status"] in TERMINAL:
            raise Conflict(f"job {job_id} is already {held['status']}; nothing to cancel", field="job_id")
        now = utc_now()
        if held["status"] == "queued":
            outcome = outcome_of(held["kind"], "cancelled", None, reason="cancelled before it started")
            db.execute(
                "UPDATE jobs SET status = 'cancelled', cancel_requested = 1, finished_at = ?, updated_at = ?,"
                " outcome = ? WHERE id = ?",
                [now, now, json.dumps(outcome), job_id],
            )
            _append(
                db,
                job_id,
                "status",
                {
                    "status": "cancelled",
                    "reason": "cancelled before it started",
                    "attempt": held["attempt"],
                    "error": None,
                    "outcome": outcome,
                },
            )
        else:
            db.execute("UPDATE jobs SET cancel_requested = 1, updated_at = ? WHERE id = ?", [now, job_id])
    return get_job(db, job_id)


def cancel_requested(db: sqlite_utils.Database, job_id: int) -> bool:
    row = db.execute("SELECT cancel_requested FROM jobs WHERE id = ?", [job_id]).fetchone()
    return bool(row and row[0])


def recover_interrupted(db: sqlite_utils.Database) -> list[int]:
    """At start-up: jobs left running by a previous server go back to the queue to resume."""
    out = []
    with write_transaction(db):
        rows = db.execute("SELECT id, attempt, cycles, kind FROM jobs WHERE status = 'running'").fetchall()
        for job_id, attempt, cycles, kind in rows:
            db.execute(
                "UPDATE jobs SET status = 'queued', worker_pid = NULL, updated_at = ? WHERE id = ?",
                [utc_now(), job_id],
            )
            _append(
                db,
                job_id,
                "status",
                {
                    "status": "queued",
                    "reason": f"the server restarted during attempt {attempt}; "
                    + (
                        "a monitor job keeps no checkpoint: it starts again from the beginning"
                        if kind == "monitor"
                        else f"resuming after {cycles} cycles"
                    ),
                    "attempt": attempt,
                },
            )
            out.append(int(job_id))
    return out


def worker_deaths(db: sqlite_utils.Database, job_id: int) -> list[dict[str, Any]]:
    """Every recorded death of a worker of the job: ``{attempt, cause, at}``, oldest first."""
    rows = db.execute(
        "SELECT json_extract(data, '$.attempt'), json_extract(data, '$.worker_death'), created_at"
        " FROM events WHERE job_id = ? AND kind = 'status' AND json_extract(data, '$.worker_death')"
        " IS NOT NULL ORDER BY seq",
        [job_id],
    ).fetchall()
    return [{"attempt": a, "cause": c, "at": t} for a, c, t in rows]


def requeue_after_death(
    db: sqlite_utils.Database, job_id: int, attempt: int, cause: str, max_deaths: int
) -> str | None:
    """A worker died during ``attempt``: back to the queue to resume from the checkpoint, or failed
    at death ``max_deaths + 1``. The cause is kept in the status event; the new status (None if the
    job had moved on)."""
    with write_transaction(db):
        row = db.execute("SELECT status, attempt, cycles, kind FROM jobs WHERE id = ?", [job_id]).fetchone()
        if row is None or row[0] != "running" or row[1] != attempt:
            return None
        deaths = len(worker_deaths(db, job_id)) + 1
        now = utc_now()
        if deaths <= max_deaths:
            db.execute(
                "UPDATE jobs SET status = 'queued', worker_pid = NULL, updated_at = ? WHERE id = ?",
                [now, job_id],
            )
            reason = (
                f"the worker of attempt {attempt} died ({cause}); resuming from the checkpoint after"
                f" {row[2]} cycles (worker death {deaths}; at most {max_deaths} are resumed)"
            )
            status = "queued"
        else:
            causes = "; ".join(d["cause"] for d in worker_deaths(db, job_id)) + f"; {cause}"
            reason = f"its worker died {deaths} times, more than the {max_deaths} resumed ({causes})"
            outcome = outcome_of(row[3], "failed", None, reason)
            db.execute(
                "UPDATE jobs SET status = 'failed', finished_at = ?, updated_at = ?, error = ?,"
                " worker_pid = NULL, outcome = ? WHERE id = ?",
                [now, now, reason, json.dumps(outcome), job_id],
            )
            status = "failed"
        _append(
            db,
            job_id,
            "status",
            {"status": status, "reason": reason, "attempt": attempt, "worker_death": cause}
            | ({"error": reason, "outcome": outcome} if status == "failed" else {}),
        )
        return status


def queued_jobs(db: sqlite_utils.Database) -> list[int]:
    return [
        int(r[0]) for r in db.execute("SELECT id FROM jobs WHERE status = 'queued' ORDER BY id").fetchall()
    ]


def events_after(
    db: sqlite_utils.Database, job_id: int, after_seq: int = 0, limit: int = 500, kind: str | None = None
) -> list[dict[str, Any]]:
    """One job's events with seq > ``after_seq``, in order; ``data`` left as JSON text."""
    sql = "SELECT id, job_id, seq, kind, data, created_at FROM events WHERE job_id = ? AND seq > ?"
    args: list[Any] = [job_id, after_seq]
    if kind is not None:
        sql += " AND kind = ?"
        args.append(kind)
    sql += " ORDER BY seq LIMIT ?"
    args.append(limit)
    cols = ("id", "job_id", "seq", "kind", "data", "created_at")
    return [dict(zip(cols, r, strict=True)) for r in db.execute(sql, args).fetchall()]


def stream_after(db: sqlite_utils.Database, after_id: int = 0, limit: int = 500) -> list[dict[str, Any]]:
    """Every job's events with id > ``after_id``, in order (the multiplexed stream)."""
    cols = ("id", "job_id", "seq", "kind", "data", "created_at")
    rows = db.execute(
        "SELECT id, job_id, seq, kind, data, created_at FROM events WHERE id > ? ORDER BY id LIMIT ?",
        [after_id, limit],
    ).fetchall()
    return [dict(zip(cols, r, strict=True)) for r in rows]


def last_event_id(db: sqlite_utils.Database) -> int:
    (n,) = db.execute("SELECT COALESCE(MAX(id), 0) FROM events").fetchone()
    return int(n)
