"""Jobs on a Dask cluster (THERMOPT_EXECUTOR=dask): they stream like local ones and give the same numbers."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from server.jobs.worker import jsonable
from thermopt_core.cell import SimulatedCell, builtin_task
from thermopt_core.optimize.pipeline import TaskOptimisation
from thermopt_core.optimize.problems import BangZeroBangTuning
from thermopt_core.optimize.run import OptimisationConfig
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import T_AMB_C, default_thermal_model
from thermopt_core.thermal.experiments import ExperimentSettings, run_experiments
from thermopt_core.thermal.identification import identify

from .conftest import LiveServer, history, wait_for_job
from .sse import read_events

distributed = pytest.importorskip(
    "distributed", reason="the Dask engine is not installed (thermopt[cluster])"
)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def dask_cluster():
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    )
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


def test_jobs_on_dask_stream_like_local_ones(tmp_path, dask_cluster):
    server = LiveServer(
        tmp_path / "data", env={"THERMOPT_EXECUTOR": "dask", "THERMOPT_EXECUTOR_ADDRESS": dask_cluster}
    ).start()
    try:
        with server.client() as c:
            opt = c.post(
                "/api/v1/jobs", json={"kind": "optimisation", "task_id": 1, "max_cycles": 15, "seed": 2}
            )
            ident = c.post("/api/v1/jobs", json={"kind": "identification", "runs": 24, "seed": 9})
            with c.stream("GET", f"/api/v1/jobs/{opt.json()['id']}/events") as resp:
                streamed = list(read_events(resp))
            job = wait_for_job(c, opt.json()["id"])
            stored = history(c, job["id"])
            assert job["status"] == "succeeded" and job["worker_pid"] is None  # not a local process
            ident_job = wait_for_job(c, ident.json()["id"])
            assert ident_job["status"] == "succeeded", ident_job
            phase = history(c, ident_job["id"], kind="progress")[0]["data"]["phase"]
            model = c.get(f"/api/v1/thermal-models/{ident_job['result']['thermal_model_id']}").json()
    finally:
        server.stop()
    assert [(int(e.id), e.event, e.json) for e in streamed] == [
        (e["seq"], e["kind"], e["data"]) for e in stored
    ]
    cycles = [e["data"] for e in stored if e["kind"] == "cycle"]
    task, thermal = builtin_task("simple"), default_thermal_model()
    reference = TaskOptimisation(
        SimulatedCell(task, thermal_model=thermal, seed=2),
        BangZeroBangTuning(task, default_rx90(), thermal),
        OptimisationConfig(max_cycles=15),
    )
    reference.run()
    assert [r.cycle_time_s for r in reference.reports] == [cy["cycle_time_s"] for cy in cycles]
    # the identification's runs went to the cluster and came back as the local computation
    assert "dask" in phase
    local = identify(
        run_experiments(ExperimentSettings(n_runs=24, seed=9)).dataset, seed=9, t_max_c=80.0, t_amb_c=T_AMB_C
    )
    # (to the last bits: the least-squares fit in another process may round differently, ~1e-16)
    np.testing.assert_allclose(
        np.asarray(model["model"]["A"]["value"]), local.model.A, rtol=1e-12, atol=1e-18
    )
    np.testing.assert_allclose(np.asarray(model["model"]["gamma"]["value"]), local.model.gamma, rtol=1e-12)


# ----- the fleet: workers without the data directory, one killed mid-job ------------------------------

PRELOAD = Path(__file__).with_name("fleet_worker_preload.py")
TIMING = {"elapsed_s", "eta_s"}


def _hiding(path: Path) -> list[str]:
    """A command prefix that runs its command in a mount namespace where ``path`` is an empty tmpfs
    (root: ``unshare --mount``; others: inside a user namespace too); [] if this machine allows neither."""
    base = ["unshare", "--mount", "--propagation", "private"]
    if os.geteuid() != 0:
        base[1:1] = ["--user", "--map-root-user"]
    hide = ["sh", "-c", 'mount -t tmpfs -o size=1m thermopt-hidden "$0" && exec "$@"', str(path)]
    if shutil.which("unshare") is None:
        return []
    probe = subprocess.run([*base, *hide, "true"], capture_output=True)
    return [*base, *hide] if probe.returncode == 0 else []


def _start_worker(address: str, name: str, cwd: Path, hide: list[str]) -> subprocess.Popen:
    """``dask worker`` in its own process (no nanny: a kill is final), in ``cwd``, the store hidden."""
    env = os.environ | {
        "PYTHONPATH": str(Path(__file__).resolve().parents[2]),
        "THERMOPT_DATA_DIR": str(cwd / "no-data-here"),
    }
    return subprocess.Popen(
        [*hide, sys.executable, "-m", "distributed.cli.dask_worker", address, "--no-nanny", "--nthreads"]
        + ["1", "--name", name, "--no-dashboard", "--local-directory", str(cwd), "--preload", str(PRELOAD)],
        cwd=cwd,
        env=env,
        stdout=(cwd / f"{name}.log").open("ab"),
        stderr=subprocess.STDOUT,
    )


@pytest.fixture
def fleet(tmp_path):
    """A LocalCluster's scheduler and two workers in another directory, in whose mount namespace the
    test's directory (the server's data) is an empty tmpfs: for them the store does not exist."""
    hide = _hiding(tmp_path)
    if not hide:
        pytest.skip("no mount namespace here (unshare) to hide the data directory from the workers")
    cwd = Path(tempfile.mkdtemp(prefix="thermopt-fleet-"))
    cluster = distributed.LocalCluster(n_workers=0, processes=True, dashboard_address=None)
    procs = {name: _start_worker(cluster.scheduler_address, name, cwd, hide) for name in ("w0", "w1")}
    client = distributed.Client(cluster.scheduler_address)
    try:
        client.wait_for_workers(2, timeout=60)
        yield client, procs
    finally:
        client.close()
        for p in procs.values():
            p.kill()
            p.wait(10)
        cluster.close()
        shutil.rmtree(cwd, ignore_errors=True)


def _worker_running(client, key_prefix: str) -> str | None:
    """The name of the worker processing the task whose key starts with ``key_prefix``."""
    info = client.scheduler_info(n_workers=-1)["workers"]
    for addr, keys in client.processing().items():
        if any(str(k).startswith(key_prefix) for k in keys):
            return info[addr]["name"]
    return None


def _reference_run(max_cycles: int, seed: int) -> tuple[list[dict], dict]:
    """The uninterrupted run's cycle reports and result, as the service serialises them."""
    task, thermal = builtin_task("simple"), default_thermal_model()
    reference = TaskOptimisation(
        SimulatedCell(task, thermal_model=thermal, seed=seed),
        BangZeroBangTuning(task, default_rx90(), thermal),
        OptimisationConfig(max_cycles=max_cycles),
    )
    result = reference.run()
    as_json = lambda value: json.loads(json.dumps(jsonable(value)))  # noqa: E731
    return [as_json(r.to_dict()) for r in reference.reports], as_json(result.to_dict())


def test_fleet_worker_killed_mid_job_resumes_on_another_without_the_store(tmp_path, fleet):
    client, procs = fleet
    data = tmp_path / "data"
    server = LiveServer(
        data, env={"THERMOPT_EXECUTOR": "dask", "THERMOPT_EXECUTOR_ADDRESS": client.scheduler.address}
    ).start()
    stores = sorted(p.name for p in data.iterdir())
    assert any(name.endswith(".db") for name in stores), stores
    seen = client.run(os.path.exists, str(data))  # what each worker sees at the store's path: nothing
    assert set(seen.values()) == {False}, seen
    max_cycles, seed = 24, 4
    try:
        with server.client() as c:
            spec = {"kind": "optimisation", "task_id": 1, "max_cycles": max_cycles, "seed": seed}
            job_id = c.post("/api/v1/jobs", json=spec | {"pace_s": 0.4}).json()["id"]
            wait_for_job(c, job_id, statuses={"running"})
            deadline = time.monotonic() + 120
            while c.get(f"/api/v1/jobs/{job_id}").json()["cycles"] < 6:
                assert time.monotonic() < deadline, "no cycles recorded"
                time.sleep(0.1)
            victim = _worker_running(client, f"thermopt-job-{job_id}-")
            assert victim in procs, victim
            procs[victim].kill()  # SIGKILL mid-job: no goodbye to the scheduler
            procs[victim].wait(10)
            job = wait_for_job(c, job_id)
            stored = history(c, job_id)
    finally:
        server.stop()
    assert job["status"] == "succeeded", job
    (survivor,) = set(procs) - {victim}
    assert procs[survivor].poll() is None
    cycles = [e["data"] for e in stored if e["kind"] == "cycle"]
    assert [cy["cycle"] for cy in cycles] == list(range(len(cycles)))  # each once, in order
    assert sum(e["kind"] == "meta" for e in stored) == 1
    reference, reference_result = _reference_run(max_cycles, seed)
    assert len(cycles) == len(reference)
    for got, want in zip(cycles, reference, strict=True):
        assert {k: v for k, v in got.items() if k in want} == want
    # The answer is the uninterrupted run's: the same settings and their expected cycle time.
    assert job["result"]["x_best"] == reference_result["x_best"]
    assert job["result"]["optimized_cycle_time_s"] == reference_result["optimized_cycle_time_s"]


def test_fleet_job_cancelled_through_the_service(tmp_path, fleet):
    client, _ = fleet
    server = LiveServer(
        tmp_path / "data",
        env={"THERMOPT_EXECUTOR": "dask", "THERMOPT_EXECUTOR_ADDRESS": client.scheduler.address},
    ).start()
    try:
        with server.client() as c:
            spec = {"kind": "optimisation", "task_id": 1, "max_cycles": 200, "seed": 1, "pace_s": 0.3}
            job_id = c.post("/api/v1/jobs", json=spec).json()["id"]
            deadline = time.monotonic() + 120
            while c.get(f"/api/v1/jobs/{job_id}").json()["cycles"] < 4:
                assert time.monotonic() < deadline, "no cycles recorded"
                time.sleep(0.1)
            assert c.post(f"/api/v1/jobs/{job_id}/cancel").status_code == 202
            job = wait_for_job(c, job_id, timeout_s=60)
            cycles = [e["data"]["cycle"] for e in history(c, job_id, kind="cycle")]
    finally:
        server.stop()
    assert job["status"] == "cancelled", job
    assert 4 <= len(cycles) < 200 and cycles == list(range(len(cycles)))
    assert job["result"] is not None  # the best feasible settings so far stand
