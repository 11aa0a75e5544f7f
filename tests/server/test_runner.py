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


def test_a_stated_progress_is_the_jobs_and_a_monitor_restart_says_it_begins_again(tmp_path):
    """Review 16: monitor and identification jobs showed progress 0.0 for the whole run, and a
    monitor job interrupted by a restart said "resuming after 0 cycles" while it began again from
    t = 0 h."""
    import json

    from server.store import jobs as jobstore
    from server.store import migrate

    db = open_database(tmp_path / "store.sqlite", create=True)
    migrate(db)
    ids = {}
    for kind in ("monitor", "identification"):
        ids[kind], _ = jobstore.create_job(db, kind, {"kind": kind}, kind)
        db.execute("UPDATE jobs SET status = 'running', attempt = 1 WHERE id = ?", [ids[kind]])
    jobstore.append_event(db, ids["identification"], "progress", {"phase": "campaign done", "progress": 0.8})
    jobstore.append_event(db, ids["monitor"], "monitor", {"t_h": 0.5, "progress": 0.25})
    jobstore.append_event(db, ids["monitor"], "alarm", {"progress": "not a number"})  # ignored
    progress = dict(db.execute("SELECT id, progress FROM jobs").fetchall())
    assert progress[ids["identification"]] == 0.8 and progress[ids["monitor"]] == 0.25
    assert sorted(jobstore.recover_interrupted(db)) == sorted(ids.values())
    reasons = {
        job_id: json.loads(data)["reason"]
        for job_id, data in db.execute("SELECT job_id, data FROM events WHERE kind = 'status'").fetchall()
    }
    assert "starts again from the beginning" in reasons[ids["monitor"]]
    assert "resuming after" in reasons[ids["identification"]]


def test_a_restarted_monitor_job_says_its_progress_begins_again():
    """Review 16b: right after a restart a monitor job still showed the earlier attempt's progress
    (0.405) until its first sample; the restart's meta event now states progress 0."""
    from pathlib import Path

    from server.jobs.monitor_worker import run_monitor
    from thermopt_core.thermal.defaults import default_thermal_model

    task = (Path(__file__).resolve().parents[2] / "thermopt_core/cell/tasks/simple.json").read_text()

    class Restarted:
        spec = {
            "task": task,
            "thermal_model": default_thermal_model().to_dict(),
            "hours": 1.0,
            "ambient_c": 25.0,
            "margin_k": 0.5,
            "reoptimise": False,
            "seed": 0,
        }
        attempt = 2
        events: list = []

        def has_meta(self):
            return True

        def event(self, kind, data):
            self.events.append((kind, data))

        def orphaned(self):  # stop right after the meta event
            return True

    job = Restarted()
    run_monitor(job)
    ((kind, meta),) = job.events
    assert kind == "meta" and meta["restart"]["attempt"] == 2 and meta["progress"] == 0.0

    class FirstAttempt(Restarted):
        attempt = 1
        events: list = []

        def has_meta(self):
            return False

    first = FirstAttempt()
    run_monitor(first)
    ((_, meta),) = first.events
    assert "restart" not in meta and "progress" not in meta
