"""Where a job's worker runs: a spawned process on this machine, or a task on a Dask / Ray cluster.

A local process is :func:`~server.jobs.worker.run_job`, writing to the store itself. On Dask, an
optimisation job is a task of the fleet (server/jobs/fleet.py): its worker may be on another machine
without the data directory, it sends its cycles to the server, which alone writes the store. On Ray a
job is still :func:`run_job` as a cluster task: its workers must reach the store's file at the same
path (a cluster on this host; docs/deploy.md). Either way a job streams the same events.
"""

from __future__ import annotations

import multiprocessing
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from thermopt_core.executor import make_executor

from .worker import run_job

__all__ = ["ClusterLauncher", "Launched", "Launcher", "ProcessLauncher"]


class Launched(Protocol):
    """A worker that was started: is it still running, and how did it end."""

    def alive(self) -> bool: ...

    def failure(self) -> str | None:
        """None if it returned normally, else what went wrong (exit code, exception)."""
        ...

    def stop(self, timeout_s: float) -> None: ...

    @property
    def pid(self) -> int | None: ...


class Launcher(Protocol):
    def launch(self, db_path: Path, job_id: int, attempt: int) -> Launched: ...

    def close(self) -> None: ...


@dataclass
class _Process:
    process: Any

    def alive(self) -> bool:
        return self.process.is_alive()

    def failure(self) -> str | None:
        self.process.join()
        code = self.process.exitcode
        return None if code == 0 else f"the worker process exited with code {code}"

    def stop(self, timeout_s: float) -> None:
        self.process.terminate()
        self.process.join(timeout_s)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()

    @property
    def pid(self) -> int | None:
        return self.process.pid


@dataclass
class ProcessLauncher:
    """One spawned process per job (``multiprocessing`` spawn: nothing shared with the server)."""

    executor_kind: str = "local"
    executor_address: str | None = None
    _ctx: Any = field(default_factory=lambda: multiprocessing.get_context("spawn"))

    def launch(self, db_path: Path, job_id: int, attempt: int) -> Launched:
        proc = self._ctx.Process(
            target=run_job,
            args=(str(db_path), job_id, attempt, os.getpid(), self.executor_kind, self.executor_address),
            name=f"thermopt-job-{job_id}",
        )
        proc.start()
        return _Process(proc)

    def close(self) -> None:
        pass


@dataclass
class _ClusterTask:
    submitted: Any

    def alive(self) -> bool:
        return not self.submitted.done()

    def failure(self) -> str | None:
        try:
            self.submitted.result()
        except Exception as exc:  # the task's own error, raised again by the client
            return f"the cluster task failed: {type(exc).__name__}: {exc}"
        return None

    def stop(self, timeout_s: float) -> None:
        # A task on a cluster is not ours to kill: its job stays running in the store, the next
        # start re-queues it with a new attempt and this task stops at its next cycle (superseded).
        pass

    @property
    def pid(self) -> int | None:
        return None


class ClusterLauncher:
    """Jobs as tasks of a Dask or Ray cluster (``THERMOPT_EXECUTOR``, ``THERMOPT_EXECUTOR_ADDRESS``):
    on Dask the fleet's (no store on the workers), on Ray :func:`run_job` writing the store."""

    def __init__(self, kind: str, address: str | None) -> None:
        self.kind, self.address = kind, address
        self._fleet: Launcher | None = None
        if kind == "dask":
            from .fleet import FleetLauncher  # imports this module: here, not at the top

            self._fleet = FleetLauncher(address)
        else:
            self.executor = make_executor(kind, address)  # type: ignore[arg-type]

    def launch(self, db_path: Path, job_id: int, attempt: int) -> Launched:
        if self._fleet is not None:
            return self._fleet.launch(db_path, job_id, attempt)
        # No parent to watch on a cluster: the attempt in the store is the lease.
        return _ClusterTask(
            self.executor.submit(run_job, str(db_path), job_id, attempt, None, self.kind, self.address)
        )

    def close(self) -> None:
        if self._fleet is not None:
            self._fleet.close()
        else:
            self.executor.close()
