"""The worker process of one job: it runs the job and writes every cycle to the store as it happens.

Spawned by :class:`~server.jobs.runner.JobRunner` with the job's id and attempt. Each cycle's
event, the optimisation checkpoint after it and the job's progress are one transaction, so a
worker killed at any instant leaves a log and a checkpoint that agree; the next attempt resumes
from that checkpoint (bit-identically, see :meth:`CellOptimisation.resume`).
"""

from __future__ import annotations

import ctypes
import json
import math
import os
import signal
import sqlite3
import sys
import threading
import time
import traceback
from dataclasses import fields
from typing import Any

import numpy as np
import sqlite_utils

from thermopt_core._blas import single_threaded_blas
from thermopt_core.cell import CycleCommand, CycleMeasurement, SimulatedCell, load_task
from thermopt_core.jsonable import jsonable
from thermopt_core.optimize.export import export_descriptors, export_result_json, export_trajectory_csv
from thermopt_core.optimize.pipeline import TaskOptimisation, make_optimisation, make_problem
from thermopt_core.optimize.run import (
    CellOptimisation,
    CycleReport,
    OptimisationConfig,
    ReplayMismatch,
    command_key,
)
from thermopt_core.robot import default_rx90
from thermopt_core.thermal import ThermalModel

from ..store import jobs as jobstore
from ..store.database import open_database
from ..store.errors import StoreFull, Superseded, is_busy, store_fault
from .external_cell import CellCancelled, CellTimeout, ExternalCell
from .sink import JobSink

__all__ = ["EXIT_DISK_FULL", "EXIT_ORPHANED", "EXIT_STORE_FAULT", "run_job", "jsonable"]

WORKER_NICENESS = 10
# How a worker that cannot write its job's outcome tells the runner why (its exit code).
EXIT_DISK_FULL, EXIT_STORE_FAULT, EXIT_ORPHANED = 74, 75, 76
PARENT_POLL_S = 0.2  # the parent watch: a server's death is noticed within this
_PR_SET_PDEATHSIG = 1
TRACE_PERIOD_S = 0.02  # the stored traces of the nominal and best cycles (plots, 3D replay)


def trace(m: CycleMeasurement, cycle: int, period_s: float = TRACE_PERIOD_S) -> dict[str, Any]:
    """A measured cycle downsampled to ``period_s``: t (N,) s; q, qd, torque (N, 6) rad, rad/s, N·m."""
    dt = float(np.median(np.diff(m.t))) if m.t.size > 1 else period_s
    k = max(1, round(period_s / dt))
    idx = np.arange(0, m.t.size, k)

    def rounded(a: np.ndarray) -> list:
        return np.round(a[idx], 6).tolist()

    return {
        "cycle": cycle,
        "cycle_time_s": m.cycle_time_s,
        "t_s": rounded(m.t),
        "q_rad": rounded(m.q),
        "qd_rad_s": rounded(m.qd),
        "torque_nm": rounded(m.torque),
        "segments": [
            {"kind": s.kind, "label": s.label, "start_s": s.start_s, "end_s": s.end_s} for s in m.segments
        ],
    }


def _retry_when_locked(fn, *args, patience_s: float = 300.0):
    """``fn(*args)``, again after a pause while the store stays locked (a backup, a long writer):
    a job waits for its store rather than failing over a lock."""
    deadline = time.monotonic() + patience_s
    delay = 0.5
    while True:
        try:
            return fn(*args)
        except sqlite3.OperationalError as exc:
            if not is_busy(exc) or time.monotonic() > deadline:  # by error code, not message
                raise
            time.sleep(delay)
            delay = min(2 * delay, 10.0)


class _RecordingCell:
    """Forwards to the cell and keeps the last measurement (for the stored traces)."""

    def __init__(self, cell: Any) -> None:
        self.cell = cell
        self.last: CycleMeasurement | None = None
        self.last_key: str | None = None

    def __getattr__(self, name: str) -> Any:
        # The simulator's truth channel (expected_truth) when the cell has one.
        return getattr(self.cell, name)

    @property
    def task(self):
        return self.cell.task

    def execute(self, command: CycleCommand | None = None) -> CycleMeasurement:
        self.last = self.cell.execute(command)
        self.last_key = command_key(command or CycleCommand.nominal())
        return self.last

    def checkpoint(self) -> dict[str, Any]:
        return self.cell.checkpoint()

    def restore(self, checkpoint: dict[str, Any]) -> None:
        self.cell.restore(checkpoint)


class _Job:
    """What a worker knows of its job, and the questions it asks the store between cycles."""

    def __init__(
        self,
        db: sqlite_utils.Database,
        job_id: int,
        attempt: int,
        parent_pid: int | None,
        executor: str = "local",
        executor_address: str | None = None,
    ) -> None:
        self.db, self.job_id, self.attempt, self.parent_pid = db, job_id, attempt, parent_pid
        self.executor, self.executor_address = executor, executor_address
        self.row = jobstore.get_job(db, job_id)
        self.spec = self.row["spec"]

    def orphaned(self) -> bool:
        # A server killed with -9 leaves its workers to init: they stop and the next server resumes.
        return self.parent_pid is not None and os.getppid() != self.parent_pid

    def superseded(self) -> bool:
        row = self.db.execute("SELECT attempt FROM jobs WHERE id = ?", [self.job_id]).fetchone()
        return row is None or row[0] != self.attempt

    def cancelled(self) -> bool:
        return jobstore.cancel_requested(self.db, self.job_id)

    def should_stop(self) -> bool:
        return self.orphaned() or self.superseded() or self.cancelled()

    # Every write of a worker waits out a locked store (_retry_when_locked), not just the cycles.
    def event(self, kind: str, data: dict[str, Any]) -> int:
        return _retry_when_locked(
            jobstore.append_event, self.db, self.job_id, kind, jsonable(data), self.attempt
        )

    def finish(self, status: str, reason: str, **kw: Any) -> None:
        _retry_when_locked(
            lambda: jobstore.finish_job(self.db, self.job_id, self.attempt, status, reason, **kw)
        )

    # What run_optimisation reads and writes: the JobSink of sink.py (fleet.py's sends it to the server).
    def saved_checkpoint(self) -> dict[str, Any] | None:
        saved = jobstore.get_checkpoint(self.db, self.job_id)
        return None if saved is None else saved[1]

    def reports(self) -> list[dict[str, Any]]:
        return _resume_reports(self.db, self.job_id)

    def has_meta(self) -> bool:
        return bool(jobstore.events_after(self.db, self.job_id, 0, limit=1, kind="meta"))

    def record_cycle(self, data: dict, checkpoint: dict, progress: float, cycles: int, artifacts: dict):
        _retry_when_locked(
            jobstore.record_cycle,
            self.db,
            self.job_id,
            self.attempt,
            "cycle",
            data,
            checkpoint,
            progress,
            cycles,
            artifacts,
        )


def _problem(spec: dict[str, Any]):
    task = load_task(spec["task"])
    thermal = ThermalModel.from_dict(spec["thermal_model"])
    if spec.get("t_max_c") is not None:
        thermal = thermal.with_limits(t_max_c=spec["t_max_c"])
    # Jobs stored before the field existed ran with the point estimate.
    confidence = float(spec.get("confidence", 0.0))
    return task, thermal, make_problem(spec["method"], task, default_rx90(), thermal, confidence=confidence)


def _resume_reports(db: sqlite_utils.Database, job_id: int) -> list[dict[str, Any]]:
    names = {f.name for f in fields(CycleReport)}
    out, after = [], 0
    while True:
        rows = jobstore.events_after(db, job_id, after, limit=1000, kind="cycle")
        if not rows:
            return out
        for r in rows:
            d = json.loads(r["data"])
            out.append({k: d[k] for k in names})
            after = r["seq"]


def _restore_nonfinite(report: dict[str, Any]) -> dict[str, Any]:
    # The log stores inf (no feasible cycle yet) as null; the dataclass wants the float back.
    if report.get("merit") is None:
        report["merit"] = math.inf
    return report


def _best_cycle(job: JobSink, result) -> dict[str, Any]:
    """The cycle that measured the answer, and what the model predicted of it (°C)."""
    if result.best_cycle is None:
        return {"best_cycle": None, "best_predicted_temperature_c": None}
    for r in job.reports():
        if r["cycle"] == result.best_cycle:
            return {"best_cycle": r["cycle"], "best_predicted_temperature_c": r["predicted_temperature_c"]}
    return {"best_cycle": result.best_cycle, "best_predicted_temperature_c": result.predicted_temperature_c}


def run_optimisation(job: JobSink) -> None:
    """Run (or resume) an optimisation job, every cycle to ``job`` (the store, or the fleet's server)."""
    spec = job.spec
    task, thermal, problem = _problem(spec)
    if spec["cell"] == "external":
        # Next to the store only: the fleet (fleet.py) runs external cells in a local process.
        cell: Any = ExternalCell(
            job.db, job.job_id, task, job.should_stop, timeout_s=float(spec.get("external_timeout_s", 600))
        )
    else:
        cell = SimulatedCell(task, thermal_model=thermal, seed=int(spec["seed"]))
    rec = _RecordingCell(cell)
    config = OptimisationConfig(
        penalty=spec["penalty"],
        solver=spec["solver"],
        max_cycles=int(spec["max_cycles"]),
        safety_screen=bool(spec["safety_screen"]),
        model_start=bool(spec["model_start"]),
        # Jobs stored before the field existed ran with its default.
        start_refinements=int(spec.get("start_refinements", 3)),
    )
    checkpoint = job.saved_checkpoint()
    elapsed0 = 0.0
    baseline = bool(spec.get("baseline", True))
    opt: CellOptimisation | TaskOptimisation
    if checkpoint is not None:
        elapsed0 = float(checkpoint.pop("elapsed_s", 0.0))
        checkpoint["reports"] = [_restore_nonfinite(r) for r in job.reports()]
        cls = TaskOptimisation if "pipeline" in checkpoint else CellOptimisation
        opt = cls.resume(rec, problem, checkpoint)
    else:
        opt = make_optimisation(spec["method"], rec, problem, config, baseline=baseline)
    if not job.has_meta():
        # once per job: a restart before the first checkpoint must not describe the job twice
        job.event(
            "meta",
            {
                "task": task.name,
                "method": spec["method"],
                "labels": problem.labels,
                "point_names": list(thermal.point_names),
                "constraint_names": problem.constraint_names,
                # Estimated from the cell's own repeats (the first noise_repeats nominal cycles,
                # then every repeated command); each cycle's event carries the values then.
                "noise_allowance": "from the cell's repeated cycles; see each cycle's noise_allowance "
                "(a cycle that is an outlier of its repeats is left out: see noise_outliers)",
                "noise_repeats": config.noise_repeats,
                # The task's parts are identified from the nominal cycles' torques; the result's
                # payloads give each one's declared and identified mass and whether it was used.
                "payloads": "identified from the nominal cycles' torques; see the result's payloads",
                "confidence": problem.confidence,
                "baseline": "uniform" if (baseline and spec["method"] != "uniform") else None,
                "t_max_c": thermal.t_max_c.tolist(),
                "max_cycles": config.max_cycles,
                "lower": problem.bounds()[0].tolist(),
                "upper": problem.bounds()[1].tolist(),
            },
        )
    pace = float(spec.get("pace_s", 0.0))
    t_start = time.monotonic()
    traced_key = None
    while True:
        if job.orphaned() or job.superseded():
            return  # the job stays running in the store; the next server resumes it
        if job.cancelled():
            opt.cancel()
            break
        t0 = time.monotonic()
        try:
            report = opt.step()
        except CellCancelled:
            if job.orphaned() or job.superseded():
                return
            opt.cancel()
            break
        if report is None:
            break
        artifacts: dict[str, Any] = {}
        if report.cycle == 0 and rec.last is not None:
            artifacts["trace:nominal"] = trace(rec.last, 0)
        # The best point's trace, from a cycle that ran it (the best may also move to an earlier
        # candidate as the allowance tightens: its trace then comes with its next repeat).
        best_key = opt.active.best_key if isinstance(opt, TaskOptimisation) else opt.best_key
        if best_key is not None and best_key != traced_key and rec.last_key == best_key:
            artifacts["trace:best"] = trace(rec.last, report.cycle)
            traced_key = best_key
        elapsed = elapsed0 + time.monotonic() - t_start
        done = opt.cycle
        eta = elapsed / done * max(config.max_cycles - done, 0) if done else None
        checkpoint = opt.checkpoint()
        checkpoint.pop("reports")
        checkpoint["elapsed_s"] = elapsed
        data = report.to_dict() | {
            "progress": done / config.max_cycles,
            "elapsed_s": elapsed,
            "eta_s": eta,
            "max_cycles": config.max_cycles,
        }
        job.record_cycle(
            jsonable(data),
            jsonable(checkpoint),
            done / config.max_cycles,
            done,
            {k: jsonable(v) for k, v in artifacts.items()},
        )
        wait = pace - (time.monotonic() - t0)
        if wait > 0:
            time.sleep(wait)
    result = opt.result()
    out = result.to_dict() | {"descriptors": export_descriptors(problem, result)} | _best_cycle(job, result)
    status = "cancelled" if result.status.value == "cancelled" else "succeeded"
    reason = (
        "cancelled by request; the best feasible settings so far stand"
        if status == "cancelled"
        else (result.stop_reason)
    )
    exports = {}
    if result.best_cycle is not None:
        exports = {
            "export:json": export_result_json(problem, result),
            "export:csv": export_trajectory_csv(problem, result),
        }
    job.finish(status, reason, result=jsonable(out), artifacts=exports)


def campaign_settings(spec: dict[str, Any]) -> Any:
    """The simulated campaign of an identification job: its runs and seed, and the targeted
    design driven near the T_max the model is for (``ExperimentSettings``)."""
    from thermopt_core.thermal.experiments import ExperimentSettings

    return ExperimentSettings(
        n_runs=int(spec["runs"]), seed=int(spec["seed"]), t_max_c=float(spec.get("t_max_c", 80.0))
    )


def run_identification(job: _Job) -> None:
    from thermopt_core.thermal.defaults import T_AMB_C
    from thermopt_core.thermal.identification import ThermalDataset, identify

    from ..store.datasets import get_dataset
    from ..store.thermal_models import add_thermal_model

    spec = job.spec
    if spec["source"] == "dataset":
        dataset = ThermalDataset.from_dict(get_dataset(job.db, int(spec["dataset_id"]))["data"])
        job.event("progress", {"phase": "dataset loaded", "progress": 0.2, "runs": dataset.n_runs})
    else:
        from thermopt_core.executor import make_executor
        from thermopt_core.thermal.experiments import run_experiments

        job.event(
            "progress",
            {"phase": f"running the simulated campaign ({job.executor} executor)", "progress": 0.0},
        )
        settings = campaign_settings(spec)
        # The runs are split across the cluster when there is one; the result is the same bit for bit.
        with make_executor(job.executor, job.executor_address) as executor:  # type: ignore[arg-type]
            dataset = run_experiments(settings, executor=executor).dataset
        job.event("progress", {"phase": "campaign done", "progress": 0.8, "runs": dataset.n_runs})
    if job.should_stop():
        if job.cancelled():
            job.finish("cancelled", "cancelled by request before the fit")
        return
    report = identify(
        dataset,
        seed=int(spec["seed"]),
        t_max_c=spec["t_max_c"],
        t_amb_c=T_AMB_C,
        provenance={"job": job.job_id, "source": spec["source"]},
    )
    existing = job.db.execute(
        "SELECT id FROM thermal_models WHERE source_job_id = ?", [job.job_id]
    ).fetchone()
    if existing is not None:  # an earlier attempt stored it before the restart: one version per job
        model_id = int(existing[0])
    else:
        model, report_json = report.model.to_dict(), jsonable(report.to_dict())
        model_id = _retry_when_locked(
            lambda: add_thermal_model(
                job.db, spec["name"], "rx90", model, report_json, job.job_id, hold=(job.job_id, job.attempt)
            )
        )
    row = job.db.execute("SELECT version FROM thermal_models WHERE id = ?", [model_id]).fetchone()
    job.finish(
        "succeeded",
        f"identified {spec['name']} v{row[0]} from {dataset.n_runs} runs",
        result=jsonable(
            {
                "thermal_model_id": model_id,
                "name": spec["name"],
                "version": row[0],
                "runs": dataset.n_runs,
                "r2": report.r2,
                "mean_rel_error": report.mean_rel_error,
                "max_rel_error": report.max_rel_error,
            }
        ),
    )


def watch_parent(parent_pid: int) -> None:
    """Stop this worker within ``PARENT_POLL_S`` of its server's death (kill -9 included): the
    kernel's parent-death signal (Linux) and a thread that polls the parent, either of which ends
    the process. Its job stays running in the store; the next server resumes it from the checkpoint."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the thread alone
        pass

    def poll() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(EXIT_ORPHANED)  # mid-write is safe: SQLite rolls an open transaction back

    if os.getppid() != parent_pid:  # the server died before the signal was armed
        os._exit(EXIT_ORPHANED)
    threading.Thread(target=poll, name="thermopt-parent-watch", daemon=True).start()


def _exit_on_store_fault(exc: BaseException) -> None:
    """A store that refuses writes (a full disk) cannot record the failure: one line on stderr and
    an exit code that names it for the runner (:func:`~server.jobs.runner.death_cause`)."""
    fault = store_fault(exc)
    if fault is None:
        return
    print(f"thermopt worker: {fault}", file=sys.stderr, flush=True)
    os._exit(EXIT_DISK_FULL if isinstance(fault, StoreFull) else EXIT_STORE_FAULT)


def run_job(
    db_path: str,
    job_id: int,
    attempt: int,
    parent_pid: int | None,
    executor: str = "local",
    executor_address: str | None = None,
) -> None:
    """A worker's entry point: a spawned process (``parent_pid`` the server) or a cluster task (None)."""
    if parent_pid is not None:
        # Ctrl-C on the server reaches the whole process group: the server stops its workers itself.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        watch_parent(parent_pid)
        # The API answers operators and PLCs while jobs compute: jobs yield the CPU to it.
        os.nice(WORKER_NICENESS)
    try:
        _run_job(db_path, job_id, attempt, parent_pid, executor, executor_address)
    except (sqlite3.Error, OSError) as exc:
        if parent_pid is None:  # a cluster task: its failure is the task's result
            raise
        _exit_on_store_fault(exc)
        raise


def _run_job(
    db_path: str,
    job_id: int,
    attempt: int,
    parent_pid: int | None,
    executor: str,
    executor_address: str | None,
) -> None:
    db = open_database(db_path)
    try:
        job = _Job(db, job_id, attempt, parent_pid, executor, executor_address)
        with single_threaded_blas():
            try:
                if job.row["kind"] == "monitor":
                    from .monitor_worker import run_monitor

                    run_monitor(job)
                else:
                    (run_optimisation if job.row["kind"] == "optimisation" else run_identification)(job)
            except Superseded:
                return
            except ReplayMismatch as exc:
                job.finish("interrupted", f"cannot resume from the checkpoint: {exc}", error=str(exc))
            except CellTimeout as exc:
                job.finish("failed", str(exc), error=str(exc))
            except Exception as exc:
                if parent_pid is not None:
                    _exit_on_store_fault(exc)  # a full disk: no traceback, no write that must fail
                traceback.print_exc(file=sys.stderr)
                message = f"{type(exc).__name__}: {exc}"
                try:
                    job.finish("failed", message, error=message)
                except Superseded:
                    return
    finally:
        db.close()
