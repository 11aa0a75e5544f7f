"""Issue 16: authorisation, CSRF and Host checks, bounded inputs, store faults as 503 / 507."""

from __future__ import annotations

import json
import sqlite3
import time

import pytest
from fastapi.testclient import TestClient

from server import Settings, create_app
from server.api import deps

CANCEL = "/api/v1/jobs/1/cancel"


def _queued_job(client) -> int:
    body = {"kind": "optimisation", "task_id": 1, "max_cycles": 6}
    return client.post("/api/v1/jobs", json=body).json()["id"]


def test_validate_needs_the_token_when_one_is_set(tmp_path):
    settings = Settings(data_dir=tmp_path / "data", viewer_enabled=False, api_token="s3cret")
    with TestClient(create_app(settings)) as c:
        task = c.get("/api/v1/tasks/1").json()["definition"]
        r = c.post("/api/v1/tasks/validate", json=task)
        assert r.status_code == 401 and r.json()["errors"][0]["field"] == "header.Authorization"
        ok = c.post("/api/v1/tasks/validate", json=task, headers={"Authorization": "Bearer s3cret"})
        assert ok.status_code == 200 and ok.json()["valid"]


def test_cross_site_cancel_is_refused(client):
    job = _queued_job(client)
    url = f"/api/v1/jobs/{job}/cancel"
    r = client.post(
        url, content=b"x", headers={"Origin": "http://evil.example", "Content-Type": "text/plain"}
    )
    assert r.status_code == 403 and r.json()["errors"][0]["field"] == "header.Origin"
    r = client.post(url, headers={"Referer": "http://evil.example/page"})
    assert r.status_code == 403 and r.json()["errors"][0]["field"] == "header.Referer"
    r = client.post(url, content=b"x", headers={"Content-Type": "text/plain"})
    assert r.status_code == 415 and r.json()["errors"][0]["field"] == "header.Content-Type"
    r = client.post(url, content=b"a=1", headers={"Content-Type": "application/x-www-form-urlencoded"})
    assert r.status_code == 415
    assert not client.get(f"/api/v1/jobs/{job}").json()["cancel_requested"]
    # the dashboard's own request: same origin, JSON
    r = client.post(url, json={}, headers={"Origin": "http://testserver"})
    assert r.status_code == 202 and r.json()["cancel_requested"]


def test_extra_allowed_origins(tmp_path):
    settings = Settings(
        data_dir=tmp_path / "data", viewer_enabled=False, allowed_origins="https://scada.plant:8443"
    )
    with TestClient(create_app(settings)) as c:
        job = _queued_job(c)
        r = c.post(f"/api/v1/jobs/{job}/cancel", headers={"Origin": "https://scada.plant:8443"})
        assert r.status_code == 202
        r = c.post("/api/v1/tasks/validate", json={}, headers={"Origin": "https://scada.plant:9999"})
        assert r.status_code == 403


def test_rebound_host_is_refused(tmp_path, monkeypatch):
    monkeypatch.delenv("THERMOPT_ALLOWED_HOSTS")
    settings = Settings(data_dir=tmp_path / "data", viewer_enabled=False)
    assert "127.0.0.1" in settings.host_names() and "localhost" in settings.host_names()
    with TestClient(create_app(settings), base_url="http://127.0.0.1:8000") as c:
        assert c.get("/api/v1/health").status_code == 200
        assert c.get("/api/v1/health", headers={"Host": "localhost:8000"}).status_code == 200
        assert c.get("/api/v1/health", headers={"Host": "rebind.attacker.example"}).status_code == 400
        r = c.post(CANCEL, json={}, headers={"Host": "rebind.attacker.example"})
        assert r.status_code == 400


def test_allowed_hosts_setting():
    s = Settings(allowed_hosts="cell7.plant, 10.0.0.7")
    assert s.host_names() == ["cell7.plant", "10.0.0.7"]
    assert "0.0.0.0" not in Settings(host="0.0.0.0").host_names()


def test_wrong_methods_are_405_and_400_is_documented(client):
    for method in ("PUT", "GET", "DELETE", "PATCH"):
        r = client.request(method, "/api/v1/tasks/validate", json={})
        assert r.status_code == 405, (method, r.text)
        assert r.headers["allow"] == "POST"
    spec = client.get("/openapi.json").json()
    for op in spec["paths"]["/api/v1/tasks"].values():
        assert {"400", "422", "503"} <= set(op["responses"])


def test_undecodable_body_is_a_400_problem(client):
    r = client.post("/api/v1/tasks", content=b"\xff\xfe{", headers={"content-type": "application/json"})
    assert r.status_code in (400, 422) and r.headers["content-type"] == "application/problem+json"


def test_deep_json_is_a_422(client):
    deep = "[" * 100_000 + "]" * 100_000
    r = client.post("/api/v1/tasks", content=deep.encode(), headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    r = client.post("/api/v1/datasets", json={"name": "deep", "format": "json", "content": deep})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "body.content"


def _task(client) -> dict:
    return client.get("/api/v1/tasks/1").json()["definition"] | {"name": "mine"}


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda t: t["cycle"][0].update(descriptor={"vel": 0.001}), "body.cycle[0].descriptor.vel"),
        (lambda t: t["cycle"][0].update(descriptor={"accel": 1e-300}), "body.cycle[0].descriptor.accel"),
        (lambda t: t["cycle"].insert(1, {"kind": "plc_wait", "mean_s": 1e308}), "body.cycle[1].mean_s"),
        (lambda t: t.update(description="x" * 10_000_000), "body.description"),
        (lambda t: t.update(name="a\x00b"), "body.name"),
        (
            lambda t: t["cycle"].insert(0, {"kind": "gripper", "action": "grip", "mass_kg": True}),
            "body.cycle[0].mass_kg",
        ),
        (
            lambda t: t["cycle"].insert(0, {"kind": "gripper", "action": "grip", "mass_kg": "4"}),
            "body.cycle[0].mass_kg",
        ),
        (lambda t: t.update(start=[0, 0, 0, 0, 0, False]), "body.start[5]"),
    ],
)
@pytest.mark.parametrize("endpoint", ["/api/v1/tasks", "/api/v1/tasks/validate"])
def test_tasks_that_cannot_run_are_refused_at_submission(client, change, field, endpoint):
    task = _task(client)
    change(task)
    t0 = time.monotonic()
    r = client.post(endpoint, json=task)
    assert time.monotonic() - t0 < 10
    if endpoint.endswith("validate"):
        assert r.status_code == 200 and not r.json()["valid"]
        assert field in [p["field"] for p in r.json()["problems"]]
    else:
        assert r.status_code == 422, r.text
        assert field in [e["field"] for e in r.json()["errors"]]


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ({"t_max_c": 20}, "body.t_max_c"),
        ({"t_max_c": 26.0}, "body.t_max_c"),
        ({"pace_s": False}, "body.pace_s"),
        ({"max_cycles": "40"}, "body.max_cycles"),
        ({"seed": True}, "body.seed"),
        ({"safety_screen": 1}, "body.safety_screen"),
    ],
)
def test_optimisations_that_cannot_run_are_refused_at_submission(client, extra, field):
    r = client.post("/api/v1/jobs", json={"kind": "optimisation", "task_id": 1, "max_cycles": 6} | extra)
    assert r.status_code == 422, r.text
    assert field in [e["field"] for e in r.json()["errors"]]


def test_a_reachable_t_max_is_accepted(client):
    r = client.post(
        "/api/v1/jobs", json={"kind": "optimisation", "task_id": 1, "max_cycles": 6, "t_max_c": 75}
    )
    assert r.status_code == 202


def _dataset_csv(runs: int) -> str:
    from thermopt_core.thermal.experiments import ExperimentSettings, run_experiments

    return run_experiments(ExperimentSettings(n_runs=runs, seed=4)).dataset.to_csv()


def test_a_one_run_dataset_is_refused_and_lists_skip_the_data(client):
    r = client.post("/api/v1/datasets", json={"name": "one", "format": "csv", "content": _dataset_csv(1)})
    assert r.status_code == 422 and "runs" in r.json()["detail"]
    ok = client.post("/api/v1/datasets", json={"name": "ok", "format": "csv", "content": _dataset_csv(13)})
    assert ok.status_code == 201
    listed = client.get("/api/v1/datasets").json()
    assert listed and all("data" not in d for d in listed)
    full = client.get(f"/api/v1/datasets/{ok.json()['id']}")
    assert full.status_code == 200 and len(full.json()["data"]["runs"]) == 13


def test_a_locked_store_is_a_503_with_retry_after_and_health_still_answers(tmp_path):
    settings = Settings(data_dir=tmp_path / "data", viewer_enabled=False, store_timeout_s=0.5)
    with TestClient(create_app(settings)) as c:
        blocker = sqlite3.connect(settings.database_path, isolation_level=None)
        blocker.execute("BEGIN EXCLUSIVE")  # a long writer (a backup) holds the store
        try:
            r = c.post("/api/v1/tasks", json=_task(c))
            assert r.status_code == 503, r.text
            assert r.headers["retry-after"] and r.headers["content-type"] == "application/problem+json"
            t0 = time.monotonic()
            h = c.get("/api/v1/health")
            assert time.monotonic() - t0 < 0.5 and h.status_code == 200
        finally:
            blocker.execute("ROLLBACK")
            blocker.close()
        assert c.post("/api/v1/tasks", json=_task(c)).status_code == 201


def test_a_full_disk_is_a_507_naming_the_cause(tmp_path, monkeypatch):
    real = deps.open_database

    def full(path, **kw):  # the store may not grow by one page: SQLITE_FULL on the next insert
        db = real(path, **kw)
        (pages,) = db.execute("PRAGMA page_count").fetchone()
        db.execute(f"PRAGMA max_page_count = {pages}")
        return db

    monkeypatch.setattr(deps, "open_database", full)
    settings = Settings(data_dir=tmp_path / "data", viewer_enabled=False)
    with TestClient(create_app(settings)) as c:
        big = {"name": "big", "format": "csv", "content": _dataset_csv(13)}
        r = c.post("/api/v1/datasets", json=big)
        assert r.status_code == 507, r.text
        assert r.headers["content-type"] == "application/problem+json"
        assert "disk is full" in r.json()["detail"]


def test_error_logging_is_rate_limited():
    import logging

    from server.api.logs import RateLimitedLog

    records: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record):
            records.append(record.getMessage())

    logger = logging.getLogger("test.ratelimit")
    logger.addHandler(Keep())
    now = [0.0]
    rl = RateLimitedLog(logger, period_s=60, clock=lambda: now[0])
    for _ in range(72):
        rl.error("disk full", "disk full")
        now[0] += 0.2
    assert len(records) == 1
    now[0] += 60
    rl.error("disk full", "disk full")
    assert len(records) == 2 and "and 71 more" in records[1]


def test_job_shows_its_worker_deaths(client):
    from server.store import jobs as jobstore
    from server.store.database import open_database

    job = _queued_job(client)
    client.post(f"/api/v1/jobs/{job}/cancel", json={})
    db = open_database(client.app.state.settings.database_path)
    try:
        assert jobstore.worker_deaths(db, job) == []
    finally:
        db.close()
    assert client.get(f"/api/v1/jobs/{job}").json()["worker_deaths"] == []
    assert json.loads(json.dumps(client.get("/api/v1/jobs").json()))["items"][0]["worker_deaths"] == []


def test_a_dead_workers_cause_is_named():
    from server.jobs.runner import death_cause
    from server.jobs.worker import EXIT_DISK_FULL

    class Proc:
        def __init__(self, code):
            self.exitcode = code

    class Worker:
        def __init__(self, code):
            self.process = Proc(code)

        def failure(self):
            return None

    assert "SIGKILL" in death_cause(Worker(-9)) and "OOM" in death_cause(Worker(-9))
    assert "disk is full" in death_cause(Worker(EXIT_DISK_FULL))
    assert "code 3" in death_cause(Worker(3))


def test_a_worker_death_requeues_then_fails_after_three(tmp_path):
    from server.store import jobs as jobstore
    from server.store.database import open_database
    from server.store.migrations import migrate

    db = open_database(tmp_path / "t.db", create=True)
    migrate(db)
    job_id, _ = jobstore.create_job(db, "optimisation", {"cell": "simulated"}, "x")
    for attempt in range(1, 5):
        assert jobstore.claim_job(db, job_id) == attempt
        status = jobstore.requeue_after_death(db, job_id, attempt, f"cause {attempt}", max_deaths=3)
        assert status == ("queued" if attempt <= 3 else "failed")
    deaths = jobstore.worker_deaths(db, job_id)
    assert [d["cause"] for d in deaths] == ["cause 1", "cause 2", "cause 3", "cause 4"]
    job = jobstore.get_job(db, job_id)
    assert job["status"] == "failed" and all(f"cause {k}" in job["error"] for k in range(1, 5))
    assert jobstore.requeue_after_death(db, job_id, 4, "again", max_deaths=3) is None
