"""The job runner: a thread of the server process that starts queued jobs in spawned workers.

At most ``max_workers`` jobs run at once; the rest wait in the queue (the store's ``queued``
status, in creation order). At start-up, jobs a previous server left running go back to the
queue and resume from their checkpoints. A worker that dies without finishing its job marks
it failed, with its exit code as the reason.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from pathlib import Path

from ..store import jobs as jobstore
from ..store.database import open_database
from ..store.errors import Conflict, Superseded
from .launchers import ClusterLauncher, Launched, Launcher, ProcessLauncher

__all__ = ["JobRunner"]

log = logging.getLogger("thermopt.jobs")


@dataclass
class _Running:
    worker: Launched
    attempt: int


class JobRunner:
    """Starts, watches and stops job workers for the store at ``db_path``."""

    def __init__(
        self,
        db_path: Path,
        max_workers: int = 2,
        poll_s: float = 0.2,
        executor: str = "local",
        executor_address: str | None = None,
    ) -> None:
        self.db_path = Path(db_path)
        self.max_workers = max_workers
        self.poll_s = poll_s
        self.executor, self.executor_address = executor, executor_address
        # Identification jobs run here and map their runs onto the executor; optimisation jobs, one
        # long sequential task each, go to the cluster when there is one.
        self._local: Launcher = ProcessLauncher(executor, executor_address)
        self._cluster: Launcher | None = None
        self._running: dict[int, _Running] = {}
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    def start(self) -> list[int]:
        """Re-queue interrupted jobs, then start the loop; returns the ids re-queued."""
        if self.executor != "local":
            self._cluster = ClusterLauncher(self.executor, self.executor_address)
        db = open_database(self.db_path)
        try:
            resumed = jobstore.recover_interrupted(db)
        finally:
            db.close()
        if resumed:
            log.info("resuming jobs left running by the previous server: %s", resumed)
        self._thread = threading.Thread(target=self._loop, name="thermopt-job-runner", daemon=True)
        self._thread.start()
        return resumed

    def wake(self) -> None:
        """Look at the queue now (a job was created)."""
        self._wake.set()

    @property
    def running(self) -> list[int]:
        with self._lock:
            return sorted(self._running)

    def _loop(self) -> None:
        db = open_database(self.db_path)
        try:
            while not self._stop.is_set():
                try:
                    self._reap(db)
                    self._launch(db)
                except Exception:  # the loop must outlive any one bad row
                    log.exception("job runner iteration failed")
                self._wake.wait(self.poll_s)
                self._wake.clear()
        finally:
            db.close()

    def _launch(self, db) -> None:
        with self._lock:
            free = self.max_workers - len(self._running)
        if free <= 0:
            return
        for job_id in jobstore.queued_jobs(db)[:free]:
            attempt = jobstore.claim_job(db, job_id)
            if attempt is None:
                continue
            (kind,) = db.execute("SELECT kind FROM jobs WHERE id = ?", [job_id]).fetchone()
            launcher = (
                self._cluster if (self._cluster is not None and kind == "optimisation") else self._local
            )
            try:
                worker = launcher.launch(self.db_path, job_id, attempt)
            except Exception as exc:  # a job nobody runs must not stay "running"
                reason = f"could not start the worker: {type(exc).__name__}: {exc}"
                log.exception("job %d: %s", job_id, reason)
                jobstore.finish_job(db, job_id, attempt, "failed", reason, error=reason)
                continue
            jobstore.set_worker_pid(db, job_id, worker.pid)
            with self._lock:
                self._running[job_id] = _Running(worker, attempt)
            where = f"process {worker.pid}" if worker.pid else f"a {self.executor} cluster task"
            log.info("job %d attempt %d started in %s", job_id, attempt, where)

    def _reap(self, db) -> None:
        with self._lock:
            done = [(j, r) for j, r in self._running.items() if not r.worker.alive()]
        for job_id, r in done:
            failure = r.worker.failure()
            row = db.execute("SELECT status, attempt FROM jobs WHERE id = ?", [job_id]).fetchone()
            if row is not None and row[0] == "running" and row[1] == r.attempt and not self._stop.is_set():
                reason = f"{failure or 'the worker returned'} before finishing the job"
                try:
                    jobstore.finish_job(db, job_id, r.attempt, "failed", reason, error=reason)
                except (Conflict, Superseded):
                    pass
                log.error("job %d: %s", job_id, reason)
            with self._lock:
                del self._running[job_id]

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the loop and the workers; their jobs stay running in the store and resume next start."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        with self._lock:
            running = list(self._running.values())
            self._running.clear()
        for r in running:
            r.worker.stop(timeout_s)
        for launcher in (self._local, self._cluster):
            if launcher is not None:
                launcher.close()
