"""Where an optimisation job's worker reads its state from and sends its cycles to: the job's *sink*.

:func:`~server.jobs.worker.run_optimisation` runs against this interface only. Two implementations:

* the worker's ``_Job`` (server/jobs/worker.py): a process next to the store, writing SQLite itself;
* :class:`~server.jobs.fleet.FleetJob`: a task on a Dask worker of another machine, which sends every
  message to the server through the scheduler; the server alone writes the store.

Either way a cycle's event, the checkpoint after it and the job's progress arrive as one message
(:meth:`JobSink.record_cycle`), so a worker lost at any instant leaves a log and a checkpoint that agree.
"""

from __future__ import annotations

from typing import Any, Protocol

__all__ = ["JobSink"]


class JobSink(Protocol):
    """One attempt of one job, as its worker sees it."""

    job_id: int
    attempt: int
    spec: dict[str, Any]

    def orphaned(self) -> bool:
        """The server that started this attempt is gone: stop, the job stays running for the next one."""
        ...

    def superseded(self) -> bool:
        """A newer attempt of the job exists: stop without writing."""
        ...

    def cancelled(self) -> bool:
        """An operator asked to cancel: end with the best settings so far."""
        ...

    def should_stop(self) -> bool: ...

    def event(self, kind: str, data: dict[str, Any]) -> int | None:
        """Append one event (``meta``, ``progress``) to the job's log."""
        ...

    def finish(self, status: str, reason: str, **kw: Any) -> None:
        """End the attempt (``result``, ``artifacts``, ``error`` as :func:`server.store.jobs.finish_job`)."""
        ...

    def saved_checkpoint(self) -> dict[str, Any] | None:
        """The checkpoint after the last recorded cycle (JSON values, without its reports), or None."""
        ...

    def reports(self) -> list[dict[str, Any]]:
        """Every recorded cycle's report (the fields of ``CycleReport``, JSON values), in cycle order."""
        ...

    def has_meta(self) -> bool:
        """The job's ``meta`` event is already in its log (written once per job)."""
        ...

    def record_cycle(
        self,
        data: dict[str, Any],
        checkpoint: dict[str, Any],
        progress: float,
        cycles: int,
        artifacts: dict[str, Any],
    ) -> None:
        """One cycle (JSON values): its event, the checkpoint after it, progress, cycle count, artifacts."""
        ...
