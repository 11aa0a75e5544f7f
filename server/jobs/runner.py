"""The job runner: a thread of the server process that starts queued jobs in spawned workers.

At most ``max_workers`` jobs run at once; the rest wait in the queue (the store's ``queued``
status, in creation order). At start-up, jobs a previous server left running go back to the
queue and resume from their checkpoints. A worker that dies without finishing its job (kill -9,
the OOM killer, a full disk) sends the job back to the queue to resume from its checkpoint, the
cause in its history; a job whose worker dies more than ``MAX_WORKER_DEATHS`` times fails with
every cause.
"""

from __future__ import annotations

import logging
import signal
import threading
from dataclasses import dataclass
from pathlib import Path

from ..api.logs import RateLimitedLog
from ..store import jobs as jobstore
from ..store.database import open_database
from .launchers import ClusterLauncher, Launched, Launcher, ProcessLauncher
from .worker import EXIT_DISK_FULL, EXIT_ORPHANED, EXIT_STORE_FAULT

__all__ = ["JobRunner", "MAX_WORKER_DEATHS", "death_cause"]

log = logging.getLogger("thermopt.jobs")

MAX_WORKER_DEATHS = 3  # deaths resumed; one more fails the job (a task that kills its worker)


def death_cause(worker: Launched) -> str:
    """Why a worker ended without finishing its job: the signal, the store fault, the exit code."""
    code = getattr(getattr(worker, "process", None), "exitcode", None)
    if code is None:
        return worker.failure() or "the worker returned without finishing the job"
    if code < 0:
        name = signal.Signals(-code).name if -code in signal.valid_signals() else f"signal {-code}"
        if -code == signal.SIGKILL:
            return f"killed by {name} (kill -9, or the kernel's OOM killer when memory ran out)"
        return f"killed by {name}"
    known = {
        EXIT_DISK_FULL: "the store's disk is full (SQLITE_FULL): the worker could not write its cycle",
        EXIT_STORE_FAULT: "the store failed the worker's writes (read-only or I/O error)",
        EXIT_ORPHANED: "the worker lost its server",
        0: "the worker returned without finishing the job",
    }
    return known.get(code, f"the worker process exited with code {code}")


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
        self._errors = RateLimitedLog(log, period_s=60.0)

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
                except Exception as exc:  # the loop must outlive any one bad row or a full disk
                    # a fault that repeats every poll (a full disk) is logged once a minute
                    self._errors.error(
                        f"{type(exc).__name__}: {exc}",
                        "job runner iteration failed: %s: %s",
                        type(exc).__name__,
                        exc,
                        exc_info=True,
                    )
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
            if not self._stop.is_set():
                cause = death_cause(r.worker)
                # raises on a store fault: the worker stays listed and is reaped again next poll
                status = jobstore.requeue_after_death(db, job_id, r.attempt, cause, MAX_WORKER_DEATHS)
                if status == "queued":
                    log.warning("job %d: worker of attempt %d died (%s); resuming", job_id, r.attempt, cause)
                    self._wake.set()
                elif status == "failed":
                    deaths = MAX_WORKER_DEATHS + 1
                    log.error("job %d: worker died %d times; failed (%s)", job_id, deaths, cause)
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
