"""A job's outcome beside its status (issue 14): an optimisation that found no feasible answer ran to
its end (``succeeded``, which clients rely on) and its outcome says ``infeasible``, no answer."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient

from server.cell_client import TERMINAL as CLIENT_TERMINAL
from server.store import jobs as jobstore
from server.store import open_database
from server.store.migrations import MIGRATIONS, migrate
from server.store.outcome import outcome_of
from thermopt_core.optimize.results import OptimisationStatus

from .conftest import TERMINAL, history, wait_for_job


@pytest.mark.parametrize("status", list(OptimisationStatus))
def test_every_result_status_of_the_core_is_an_outcome(status: OptimisationStatus) -> None:
    out = outcome_of("optimisation", "succeeded", {"status": status.value, "best_cycle": 3})
    assert out["value"] == status.value
    assert out["answer"] is (status not in (OptimisationStatus.INFEASIBLE, OptimisationStatus.RUNNING))
    assert out["message"] and len(out["message"]) < 120


def test_outcomes_of_the_other_kinds_and_ends() -> None:
    assert outcome_of("optimisation", "running", None) is None
    assert outcome_of("monitor", "queued", None) is None
    infeasible = outcome_of("optimisation", "succeeded", {"status": "infeasible"})
    assert infeasible == {"value": "infeasible", "answer": False, "message": "finished — no feasible answer"}
    early = outcome_of("optimisation", "cancelled", {"status": "cancelled", "best_cycle": None})
    assert early["value"] == "cancelled" and early["answer"] is False
    uniform = outcome_of(
        "optimisation", "succeeded", {"status": "converged", "answer_source": "uniform", "problem": "bzb"}
    )
    assert uniform["answer"] and "uniform derating" in uniform["message"]
    good = {"name": "rx90", "version": 3, "runs": 100, "r2": [0.99, 0.98, 0.97, 0.99, 0.95, 0.96]}
    assert outcome_of("identification", "succeeded", good) == {
        "value": "identified",
        "answer": True,
        "message": "identified rx90 v3 from 100 runs",
    }
    poor = outcome_of("identification", "succeeded", good | {"r2": [0.99, 0.168, 0.97, None, 0.95, 0.96]})
    assert "no job takes this model by default" in poor["message"] and "point 4" in poor["message"]
    idle = outcome_of(
        "optimisation",
        "succeeded",
        {
            "status": "converged",
            "best_cycle": 4,
            "answer_source": "uniform",
            "problem": "bzb",
            "method_ran": False,
        },
    )
    assert idle["answer"] and "did not run" in idle["message"]  # (review 17: nothing left for bzb)
    monitored = outcome_of("monitor", "succeeded", {"hours": 8.0, "alarms": [{}, {}]})
    assert monitored == {"value": "monitored", "answer": True, "message": "8 h monitored, 2 alarms"}
    assert outcome_of("monitor", "cancelled", {"hours": 8.0, "alarms": []})["value"] == "cancelled"
    failed = outcome_of("optimisation", "failed", None, "ThermalModelError: T_amb + γ = 5000 °C")
    assert failed == {"value": "failed", "answer": False, "message": "ThermalModelError: T_amb + γ = 5000 °C"}
    assert len(outcome_of("identification", "failed", None, "x" * 5000)["message"]) == 300
    assert outcome_of("identification", "interrupted", None, "no checkpoint")["value"] == "interrupted"
    assert outcome_of("identification", "cancelled", None)["message"] == "cancelled before any result"


def test_the_status_stays_what_clients_know() -> None:
    """The outcome is a new field: the status values and the clients' terminal sets are unchanged."""
    assert set(CLIENT_TERMINAL) == set(TERMINAL) == set(jobstore.TERMINAL)


def test_an_infeasible_optimisation_says_so_in_its_outcome(client: TestClient) -> None:
    """T_max 46.5 °C, just above the J6 motor's rest temperature (46.4 °C): no cycle can keep to it."""
    body = {"kind": "optimisation", "task_id": 1, "max_cycles": 6, "t_max_c": 46.5}
    created = client.post("/api/v1/jobs", json=body)
    assert created.status_code == 202 and created.json()["outcome"] is None  # not finished
    job = wait_for_job(client, created.json()["id"])
    assert job["status"] == "succeeded", job  # it ran to its end: clients wait for this as before
    assert job["result"]["status"] == "infeasible"
    assert job["outcome"] == {
        "value": "infeasible",
        "answer": False,
        "message": "finished — no feasible answer",
    }
    listed = next(j for j in client.get("/api/v1/jobs").json()["items"] if j["id"] == job["id"])
    assert listed["outcome"] == job["outcome"] and listed["result"] is None  # lists read no result
    last = history(client, job["id"], kind="status")[-1]["data"]
    assert last["status"] == "succeeded" and last["outcome"] == job["outcome"]


def test_a_cancelled_queued_job_and_the_openapi(client: TestClient, settings) -> None:
    db = open_database(settings.database_path)
    try:
        job_id, _ = jobstore.create_job(db, "identification", {"kind": "identification"}, "queued one")
        jobstore.request_cancel(db, job_id)
    finally:
        db.close()
    job = client.get(f"/api/v1/jobs/{job_id}").json()
    assert job["status"] == "cancelled"
    assert job["outcome"] == {"value": "cancelled", "answer": False, "message": "cancelled before any result"}
    assert history(client, job_id, kind="status")[-1]["data"]["outcome"] == job["outcome"]
    schema = client.get("/openapi.json").json()["components"]["schemas"]
    assert {"value", "answer", "message"} <= set(schema["JobOutcome"]["properties"])
    assert "infeasible" in schema["JobOutcome"]["properties"]["value"]["description"]


def test_jobs_finished_before_the_outcome_existed_get_theirs(tmp_path) -> None:
    db = open_database(tmp_path / "old.db", create=True)
    try:
        MIGRATIONS.apply(db, stop_before="m002_job_outcome")
        rows = [
            ("optimisation", "succeeded", {"status": "infeasible"}, None),
            ("optimisation", "succeeded", {"status": "converged", "best_cycle": 9}, None),
            ("identification", "failed", None, "a dataset no fit can use"),
            ("optimisation", "running", None, None),
        ]
        for kind, status, result, error in rows:
            db.execute(
                "INSERT INTO jobs (kind, status, spec, label, created_at, attempt, cancel_requested, result,"
                " error) VALUES (?, ?, '{}', 'old', '2026-01-01T00:00:00Z', 1, 0, ?, ?)",
                [kind, status, None if result is None else json.dumps(result), error],
            )
        assert migrate(db) == ["m002_job_outcome"]
        values = [
            None if o is None else json.loads(o)
            for (o,) in db.execute("SELECT outcome FROM jobs ORDER BY id")
        ]
        assert [v and v["value"] for v in values] == ["infeasible", "converged", "failed", None]
        assert [v and v["answer"] for v in values] == [False, True, False, None]
        assert jobstore.get_job(db, 1)["outcome"]["value"] == "infeasible"
    finally:
        db.close()


def test_a_job_failed_by_its_workers_deaths_has_a_failed_outcome(tmp_path) -> None:
    db = open_database(tmp_path / "t.db", create=True)
    try:
        migrate(db)
        job_id, _ = jobstore.create_job(db, "optimisation", {"cell": "simulated"}, "x")
        for attempt in range(1, 5):
            jobstore.claim_job(db, job_id)
            assert jobstore.get_job(db, job_id)["outcome"] is None  # running or queued again
            jobstore.requeue_after_death(db, job_id, attempt, f"cause {attempt}", max_deaths=3)
        job = jobstore.get_job(db, job_id)
        assert job["status"] == "failed" and job["outcome"]["value"] == "failed"
        assert job["outcome"]["answer"] is False and job["outcome"]["message"].startswith(
            "its worker died 4 times"
        )
        last = jobstore.events_after(db, job_id, 0, limit=100, kind="status")[-1]
        assert json.loads(last["data"])["outcome"] == job["outcome"]
    finally:
        db.close()
