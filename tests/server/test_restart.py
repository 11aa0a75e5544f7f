"""A server killed with -9 mid-job: on restart the job resumes from its checkpoint, history intact."""

from __future__ import annotations

import os
import time

from thermopt_core.cell import SimulatedCell, builtin_task
from thermopt_core.optimize.pipeline import TaskOptimisation
from thermopt_core.optimize.problems import BangZeroBangTuning
from thermopt_core.optimize.run import OptimisationConfig
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model

from .conftest import LiveServer, history, wait_for_job

CYCLES = 30


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is dead for our purpose
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_kill_9_restart_resumes_without_gap_or_duplicate(tmp_path):
    server = LiveServer(tmp_path / "data").start()
    try:
        with server.client() as c:
            body = {"kind": "optimisation", "task_id": 1, "max_cycles": CYCLES, "seed": 5, "pace_s": 0.15}
            job_id = c.post("/api/v1/jobs", json=body).json()["id"]
            deadline = time.monotonic() + 90
            while (job := c.get(f"/api/v1/jobs/{job_id}").json())["cycles"] < 8:
                assert time.monotonic() < deadline, job
                time.sleep(0.1)
            worker = job["worker_pid"]
        server.kill9()
        # the orphaned worker notices its parent is gone and stops within a cycle or two
        deadline = time.monotonic() + 20
        while _pid_alive(worker):
            assert time.monotonic() < deadline, "the orphaned worker kept running"
            time.sleep(0.1)
        server.start()
        with server.client() as c:
            job = wait_for_job(c, job_id)
            events = history(c, job_id)
    finally:
        server.stop()
    assert job["status"] == "succeeded", job
    assert job["attempt"] == 2
    assert [e["seq"] for e in events] == list(range(1, len(events) + 1))
    cycles = [e["data"] for e in events if e["kind"] == "cycle"]
    assert [cy["cycle"] for cy in cycles] == list(range(CYCLES))
    statuses = [(e["data"]["status"], e["data"]["attempt"]) for e in events if e["kind"] == "status"]
    assert statuses == [("queued", 0), ("running", 1), ("queued", 1), ("running", 2), ("succeeded", 2)]
    assert sum(e["kind"] == "meta" for e in events) == 1

    # The resumed run is the run that was never interrupted, cycle for cycle.
    task, thermal = builtin_task("simple"), default_thermal_model()
    reference = TaskOptimisation(
        SimulatedCell(task, thermal_model=thermal, seed=5),
        BangZeroBangTuning(task, default_rx90(), thermal),
        OptimisationConfig(max_cycles=CYCLES),
    )
    reference.run()
    assert [r.cycle_time_s for r in reference.reports] == [cy["cycle_time_s"] for cy in cycles]
    assert [r.x for r in reference.reports] == [cy["x"] for cy in cycles]
    assert reference.result().optimized_cycle_time_s == job["result"]["optimized_cycle_time_s"]
