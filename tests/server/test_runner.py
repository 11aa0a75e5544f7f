"""The job runner: a worker that cannot start fails its job; a locked store is waited out, not fatal."""

from __future__ import annotations

import time

import pytest
from fastapi.testclient import TestClient

from server import Settings, create_app
from server.store import open_database

from .conftest import history, wait_for_job


class _BrokenLauncher:
    def launch(self, db_path, job_id, attempt):
        raise OSError(24, "Too many open files")

    def close(self) -> None:
        pass


def test_a_worker_that_cannot_start_fails_its_job(client: TestClient):
    client.app.state.runner._local = _BrokenLauncher()
    job = client.post("/api/v1/jobs", json={"kind": "optimisation", "task_id": 1, "max_cycles": 6}).json()
    done = wait_for_job(client, job["id"], timeout_s=20)
    assert done["status"] == "failed" and "could not start the worker" in done["error"]
    assert "Too many open files" in done["error"]
    assert [e["data"]["status"] for e in history(client, job["id"], kind="status")] == [
        "queued",
        "running",
        "failed",
    ]


@pytest.mark.slow
def test_a_store_locked_for_longer_than_the_busy_timeout(tmp_path):
    settings = Settings(data_dir=tmp_path / "data", viewer_enabled=False)
    with TestClient(create_app(settings)) as client:
        body = {"kind": "optimisation", "task_id": 1, "max_cycles": 20, "pace_s": 0.2}
        job = client.post("/api/v1/jobs", json=body).json()
        wait_for_job(client, job["id"], statuses={"running"})
        while client.get(f"/api/v1/jobs/{job['id']}").json()["cycles"] < 2:
            time.sleep(0.1)
        holder = open_database(settings.database_path)
        holder.execute("BEGIN IMMEDIATE")  # a long writer: a backup, a migration by hand
        try:
            r = client.post("/api/v1/jobs", json=body)  # waits the 10 s busy timeout, then gives up
            assert r.status_code == 503 and r.headers["retry-after"] == "2"
            assert client.get(f"/api/v1/jobs/{job['id']}").status_code == 200  # reads go on (WAL)
            time.sleep(2)
        finally:
            holder.execute("ROLLBACK")
            holder.close()
        done = wait_for_job(client, job["id"])
        assert done["status"] == "succeeded" and done["cycles"] == 20  # the worker waited, then went on
        cycles = [e["data"]["cycle"] for e in history(client, job["id"], kind="cycle")]
        assert cycles == list(range(20))
