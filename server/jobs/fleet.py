"""Optimisation jobs on a Dask fleet whose workers never touch the store: they compute, the server writes.

A job is one Dask task, :func:`run_fleet_job`, given the job's spec. Its :class:`FleetJob` sink sends
every message (``meta``, each cycle with its checkpoint, the result) to a Dask ``Queue`` named for the
server; the server's :class:`FleetLauncher` drains it into the store, the only writer. State flows back
through Dask ``Variable``s:

* ``<prefix>-state-<nonce>``: the checkpoint and reports a task resumes from, answered to its ``hello``.
  Dask runs a task again on another worker when its worker dies; the new run says ``hello``, and since
  the queue is in order, the server answers after applying every cycle the lost worker sent: the job
  continues from its last recorded cycle, bit-identically (``CellOptimisation.resume``). A cycle
  computed twice (sent, then lost before its checkpoint reached the new run) is recorded once.
* ``<prefix>-control-<job>``: the attempt the server runs and whether to cancel or stop: the lease
  of the store's ``attempt`` column, seen by a worker without the store.
* ``<prefix>-heartbeat``: a counter the server increments; a task that sees it frozen for
  ``ORPHAN_AFTER_S`` stops (its server is gone; the next server resumes the job from the store).

External-cell jobs read the PLC's measurements from the store: they stay in a local process.
"""

from __future__ import annotations

import json
import logging
import threading
import time
import uuid
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from thermopt_core._blas import single_threaded_blas
from thermopt_core.optimize.run import CycleReport, ReplayMismatch

from ..store import jobs as jobstore
from ..store.database import open_database
from ..store.errors import Conflict, NotFound, Superseded
from .launchers import Launched, ProcessLauncher
from .worker import _resume_reports, _retry_when_locked, jsonable, run_optimisation

__all__ = ["FleetJob", "FleetLauncher", "run_fleet_job"]

log = logging.getLogger("thermopt.jobs.fleet")

ORPHAN_AFTER_S = 60.0
HEARTBEAT_S = 1.0
STATE_TIMEOUT_S = 120.0
_REPORT_FIELDS = tuple(f.name for f in fields(CycleReport))


def _dumps(message: Any) -> str:
    return json.dumps(message, allow_nan=False)


# ----- the worker's side -----------------------------------------------------------------------------


class FleetJob:
    """The :class:`~server.jobs.sink.JobSink` of a task on a Dask worker: no store, only the scheduler."""

    def __init__(self, prefix: str, job_id: int, attempt: int, spec: dict[str, Any]) -> None:
        from distributed import Queue, Variable

        self.prefix, self.job_id, self.attempt, self.spec = prefix, job_id, attempt, spec
        self._queue = Queue(f"{prefix}-queue")
        self._control = Variable(f"{prefix}-control-{job_id}")
        self._heartbeat = Variable(f"{prefix}-heartbeat")
        self._Variable = Variable
        self._beat: tuple[Any, float] = (None, time.monotonic())
        self._checkpoint: dict[str, Any] | None = None
        self._reports: list[dict[str, Any]] = []
        self._has_meta = False
        self._stop_reason: str | None = None

    def _send(self, kind: str, **body: Any) -> None:
        self._queue.put(_dumps({"kind": kind, "job": self.job_id, "attempt": self.attempt} | body))

    def start(self) -> bool:
        """Ask the server where the job stands (after every message sent before); False: superseded."""
        nonce = uuid.uuid4().hex
        self._send("hello", nonce=nonce)
        state_var = self._Variable(f"{self.prefix}-state-{nonce}")
        state = json.loads(state_var.get(timeout=STATE_TIMEOUT_S))
        state_var.delete()
        if state.get("superseded"):
            return False
        self._checkpoint, self._reports = state["checkpoint"], state["reports"]
        self._has_meta = bool(state["has_meta"])
        return True

    def _control_state(self) -> dict[str, Any]:
        try:
            return json.loads(self._control.get(timeout=10))
        except TimeoutError:
            return {}

    def orphaned(self) -> bool:
        try:
            beat = self._heartbeat.get(timeout=10)
        except TimeoutError:
            beat = None
        if beat != self._beat[0]:
            self._beat = (beat, time.monotonic())
            return False
        return time.monotonic() - self._beat[1] > ORPHAN_AFTER_S

    def superseded(self) -> bool:
        control = self._control_state()
        return control.get("attempt") != self.attempt or bool(control.get("stop"))

    def cancelled(self) -> bool:
        control = self._control_state()
        return control.get("attempt") == self.attempt and bool(control.get("cancel"))

    def should_stop(self) -> bool:
        return self.orphaned() or self.superseded() or self.cancelled()

    def event(self, kind: str, data: dict[str, Any]) -> None:
        self._send("event", event=kind, data=jsonable(data))
        if kind == "meta":
            self._has_meta = True

    def finish(self, status: str, reason: str, **kw: Any) -> None:
        self._send("finish", status=status, reason=reason, kw=jsonable(kw))

    def saved_checkpoint(self) -> dict[str, Any] | None:
        return None if self._checkpoint is None else json.loads(_dumps(self._checkpoint))

    def reports(self) -> list[dict[str, Any]]:
        return [dict(r) for r in self._reports]

    def has_meta(self) -> bool:
        return self._has_meta

    def record_cycle(
        self,
        data: dict[str, Any],
        checkpoint: dict[str, Any],
        progress: float,
        cycles: int,
        artifacts: dict[str, Any],
    ) -> None:
        message = {
            "data": data,
            "checkpoint": checkpoint,
            "progress": progress,
            "cycles": cycles,
            "artifacts": artifacts,
        }
        self._send("cycle", **message)
        # The report as the store gives it back: through JSON (tuples become lists, inf became null).
        self._reports.append({k: v for k, v in json.loads(_dumps(data)).items() if k in _REPORT_FIELDS})


def run_fleet_job(prefix: str, job_id: int, attempt: int, spec: dict[str, Any]) -> str:
    """The Dask task of one optimisation job: how it ended (``finished``, ``superseded``, ``stopped``)."""
    job = FleetJob(prefix, job_id, attempt, spec)
    if not job.start():
        return "superseded"
    with single_threaded_blas():
        try:
            run_optimisation(job)
        except Superseded:
            return "superseded"
        except ReplayMismatch as exc:
            job.finish("interrupted", f"cannot resume from the checkpoint: {exc}", error=str(exc))
        except Exception as exc:  # the job's own failure, reported like a local worker's
            log.exception("job %d attempt %d failed", job_id, attempt)
            message = f"{type(exc).__name__}: {exc}"
            job.finish("failed", message, error=message)
    return "finished"


# ----- the server's side -----------------------------------------------------------------------------


@dataclass
class _Task:
    """A job's task on the fleet, as the runner watches it (:class:`~server.jobs.launchers.Launched`)."""

    launcher: FleetLauncher
    job_id: int
    attempt: int
    future: Any
    finished: bool = False  # its ``finish`` message is in the store
    done_at: float | None = None

    def alive(self) -> bool:
        if self.finished or not self.future.done():
            return not self.finished
        # Done: alive until the drainer has applied everything the task sent (one empty queue since).
        if self.done_at is None:
            self.done_at = time.monotonic()
        return self.launcher.idle_since <= self.done_at

    def failure(self) -> str | None:
        if self.future.status == "error":
            exc = self.future.exception()
            return f"the fleet task failed: {type(exc).__name__}: {exc}"
        if self.future.status == "cancelled":
            return "the fleet task was cancelled"
        return None

    def stop(self, timeout_s: float) -> None:
        self.launcher.set_control(self.job_id, self.attempt, stop=True)
        self.future.cancel()

    @property
    def pid(self) -> int | None:
        return None


@dataclass
class FleetLauncher:
    """Optimisation jobs on the Dask scheduler at ``address`` (None: a LocalCluster of ``max_workers``),
    every store write done here by one drainer thread; external-cell jobs in local processes."""

    address: str | None = None
    max_workers: int | None = None
    poll_s: float = 0.05
    prefix: str = field(default_factory=lambda: f"thermopt-fleet-{uuid.uuid4().hex[:12]}")

    def __post_init__(self) -> None:
        from thermopt_core.executor import DaskExecutor

        self._executor = DaskExecutor(self.address, self.max_workers)
        self.client = self._executor.client
        from distributed import Queue, Variable

        self._Variable = Variable
        self._queue = Queue(f"{self.prefix}-queue", client=self.client)
        self._heartbeat = Variable(f"{self.prefix}-heartbeat", client=self.client)
        self._heartbeat.set(0)
        self._local = ProcessLauncher("dask", self.address)
        self._tasks: dict[int, _Task] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._db_path: Path | None = None
        self.idle_since = time.monotonic()

    # -- Launcher
    def launch(self, db_path: Path, job_id: int, attempt: int) -> Launched:
        db = open_database(db_path)
        try:
            spec = jobstore.get_job(db, job_id)["spec"]
        finally:
            db.close()
        if spec.get("cell") == "external":
            return self._local.launch(db_path, job_id, attempt)
        self._start_drainer(db_path)
        self.set_control(job_id, attempt)
        future = self.client.submit(
            run_fleet_job,
            self.prefix,
            job_id,
            attempt,
            spec,
            key=f"thermopt-job-{job_id}-{attempt}-{uuid.uuid4().hex[:8]}",
            pure=False,
        )
        task = _Task(self, job_id, attempt, future)
        with self._lock:
            self._tasks[job_id] = task
        return task

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(10)
        try:
            self._heartbeat.delete()
        except Exception:  # the scheduler may already be gone
            pass
        self._executor.close()

    # -- control
    def set_control(self, job_id: int, attempt: int, cancel: bool = False, stop: bool = False) -> None:
        var = self._Variable(f"{self.prefix}-control-{job_id}", client=self.client)
        var.set(_dumps({"attempt": attempt, "cancel": cancel, "stop": stop}))

    # -- the drainer: the only writer of the fleet's messages
    def _start_drainer(self, db_path: Path) -> None:
        if self._thread is not None:
            return
        self._db_path = Path(db_path)
        self._thread = threading.Thread(target=self._drain_loop, name="thermopt-fleet-drainer", daemon=True)
        self._thread.start()

    def _drain_loop(self) -> None:
        assert self._db_path is not None
        db = open_database(self._db_path)
        beat, next_beat, cancels = 0, 0.0, set()
        try:
            while not self._stop.is_set():
                try:
                    if time.monotonic() >= next_beat:
                        beat += 1
                        self._heartbeat.set(beat)
                        next_beat = time.monotonic() + HEARTBEAT_S
                        cancels = self._forward_cancels(db, cancels)
                    messages = self._next_messages()
                    if not messages:
                        continue
                    for raw in messages:
                        self._apply(db, json.loads(raw))
                except Exception:  # the drainer must outlive any one bad message or a scheduler hiccup
                    log.exception("fleet drainer iteration failed")
                    time.sleep(self.poll_s)
        finally:
            db.close()

    def _next_messages(self) -> list[str]:
        """Every message queued now (none: a pause of ``poll_s``). A blocking get with a timeout would
        make the scheduler log a TimeoutError at every pause."""
        t_asked = time.monotonic()
        messages = self._queue.get(batch=True)
        if not messages:
            self.idle_since = t_asked
            self._stop.wait(self.poll_s)
        return messages

    def _forward_cancels(self, db, already: set[int]) -> set[int]:
        with self._lock:
            running = {j: t.attempt for j, t in self._tasks.items() if not t.finished}
        out = already & set(running)
        for job_id, attempt in running.items():
            if job_id not in out and jobstore.cancel_requested(db, job_id):
                self.set_control(job_id, attempt, cancel=True)
                out.add(job_id)
        return out

    def _current(self, db, job_id: int, attempt: int) -> tuple[bool, int]:
        row = db.execute("SELECT status, attempt, cycles FROM jobs WHERE id = ?", [job_id]).fetchone()
        ok = row is not None and row[0] == "running" and row[1] == attempt
        return ok, (int(row[2] or 0) if row is not None else 0)

    def _apply(self, db, m: dict[str, Any]) -> None:
        job_id, attempt, kind = int(m["job"]), int(m["attempt"]), m["kind"]
        current, cycles = self._current(db, job_id, attempt)
        if kind == "hello":
            self._answer_hello(db, job_id, current, m["nonce"])
            return
        if not current:
            # An attempt the store no longer runs (superseded, or finished): tell it to stop.
            self._stop_stale(job_id, attempt)
            return
        try:
            if kind == "cycle":
                if int(m["cycles"]) != cycles + 1:
                    return  # computed again after a lost worker: already recorded
                _retry_when_locked(
                    jobstore.record_cycle,
                    db,
                    job_id,
                    attempt,
                    "cycle",
                    m["data"],
                    m["checkpoint"],
                    float(m["progress"]),
                    int(m["cycles"]),
                    m["artifacts"],
                )
            elif kind == "event":
                if m["event"] == "meta" and jobstore.events_after(db, job_id, 0, limit=1, kind="meta"):
                    return
                _retry_when_locked(jobstore.append_event, db, job_id, m["event"], m["data"], attempt)
            elif kind == "finish":
                kw = m["kw"]
                _retry_when_locked(
                    lambda: jobstore.finish_job(db, job_id, attempt, m["status"], m["reason"], **kw)
                )
                with self._lock:
                    task = self._tasks.get(job_id)
                    if task is not None and task.attempt == attempt:
                        task.finished = True
                        del self._tasks[job_id]
                self._Variable(f"{self.prefix}-control-{job_id}", client=self.client).delete()
            else:
                log.error("job %d: unknown fleet message %r", job_id, kind)
        except (Conflict, Superseded, NotFound):
            self._stop_stale(job_id, attempt)

    def _stop_stale(self, job_id: int, attempt: int) -> None:
        """Stop ``attempt`` of the job, unless this service already runs a newer one (its control stays)."""
        with self._lock:
            task = self._tasks.get(job_id)
        if task is None or task.attempt == attempt:
            self.set_control(job_id, attempt, stop=True)

    def _answer_hello(self, db, job_id: int, current: bool, nonce: str) -> None:
        if current:
            saved = jobstore.get_checkpoint(db, job_id)
            state = {
                "checkpoint": None if saved is None else saved[1],
                "reports": _resume_reports(db, job_id),
                "has_meta": bool(jobstore.events_after(db, job_id, 0, limit=1, kind="meta")),
            }
        else:
            state = {"superseded": True}
        self._Variable(f"{self.prefix}-state-{nonce}", client=self.client).set(_dumps(state))
