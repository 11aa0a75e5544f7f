"""Jobs on a Dask cluster (THERMOPT_EXECUTOR=dask): they stream like local ones and give the same numbers."""

from __future__ import annotations

import numpy as np
import pytest

from thermopt_core.cell import SimulatedCell, builtin_task
from thermopt_core.optimize.problems import BangZeroBangTuning
from thermopt_core.optimize.run import CellOptimisation, OptimisationConfig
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
    reference = CellOptimisation(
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
