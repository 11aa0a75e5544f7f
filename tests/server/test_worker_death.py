"""A dead worker's job resumes from its checkpoint; an orphaned worker stops (issue 16, items 4-6)."""

from __future__ import annotations

import os
import signal
import time

import pytest

from thermopt_core.cell import SimulatedCell, builtin_task
from thermopt_core.optimize.pipeline import TaskOptimisation
from thermopt_core.optimize.problems import BangZeroBangTuning
from thermopt_core.optimize.run import OptimisationConfig
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model

from .conftest import LiveServer, history, wait_for_job
from .test_restart import _pid_alive

pytestmark = pytest.mark.slow

CYCLES = 24
BODY = {"kind": "optimisation", "task_id": 1, "max_cycles": CYCLES, "seed": 7, "pace_s": 0.15}


def _wait(c, job_id: int, cycles: int, other_than_pid: int | None = None) -> dict:
    deadline = time.monotonic() + 120
    while True:
        job = c.get(f"/api/v1/jobs/{job_id}").json()
        if job["cycles"] >= cycles and job["worker_pid"] and job["worker_pid"] != other_than_pid:
            return job
        assert time.monotonic() < deadline, job
        time.sleep(0.05)


def _reference() -> TaskOptimisation:
    task, thermal = builtin_task("simple"), default_thermal_model()
    run = TaskOptimisation(
        SimulatedCell(task, thermal_model=thermal, seed=7),
        BangZeroBangTuning(task, default_rx90(), thermal),
        OptimisationConfig(max_cycles=CYCLES),
    )
    run.run()
    return run


def test_worker_killed_at_three_points_resumes_to_the_uninterrupted_history(tmp_path):
    server = LiveServer(tmp_path / "data").start()
    try:
        with server.client() as c:
            job_id = c.post("/api/v1/jobs", json=BODY).json()["id"]
            pid = None
            for at in (1, 9, CYCLES - 2):
                job = _wait(c, job_id, at, other_than_pid=pid)
                pid = job["worker_pid"]
                os.kill(pid, signal.SIGKILL)
            job = wait_for_job(c, job_id)
            events = history(c, job_id)
    finally:
        server.stop()
    assert job["status"] == "succeeded", job
    assert job["attempt"] == 4
    assert len(job["worker_deaths"]) == 3
    assert all("SIGKILL" in d["cause"] for d in job["worker_deaths"]), job["worker_deaths"]
    assert [e["seq"] for e in events] == list(range(1, len(events) + 1))
    cycles = [e["data"] for e in events if e["kind"] == "cycle"]
    assert [cy["cycle"] for cy in cycles] == list(range(CYCLES))
    reference = _reference()
    assert [r.cycle_time_s for r in reference.reports] == [cy["cycle_time_s"] for cy in cycles]
    assert [r.x for r in reference.reports] == [cy["x"] for cy in cycles]
    ref = reference.result()
    assert ref.optimized_cycle_time_s == job["result"]["optimized_cycle_time_s"]
    assert job["result"]["max_true_transient_c"] == ref.max_true_transient_c  # item 6


def test_orphaned_worker_stops_within_two_seconds(tmp_path):
    server = LiveServer(tmp_path / "data").start()
    try:
        with server.client() as c:
            job_id = c.post("/api/v1/jobs", json=BODY | {"max_cycles": 200}).json()["id"]
            worker = _wait(c, job_id, 2)["worker_pid"]
        server.kill9()
        t0 = time.monotonic()
        while _pid_alive(worker) and time.monotonic() - t0 < 10:
            time.sleep(0.02)
        stopped_after = time.monotonic() - t0
    finally:
        server.stop()
    assert stopped_after < 2.0, f"the orphaned worker ran {stopped_after:.2f} s after its server died"


def test_resume_after_the_last_cycle_keeps_the_truth(tmp_path):
    """Item 6: the checkpoint written with the last cycle carries the truth the result reports."""
    from thermopt_core.optimize.pipeline import TaskOptimisation as Run

    reference = _reference()
    task, thermal = builtin_task("simple"), default_thermal_model()
    cp = reference.checkpoint()
    resumed = Run.resume(
        SimulatedCell(task, thermal_model=thermal, seed=7),
        BangZeroBangTuning(task, default_rx90(), thermal),
        cp,
    )
    assert resumed.step() is None
    assert resumed.result().max_true_transient_c == reference.result().max_true_transient_c is not None
