"""Monitor jobs over REST: alarms in the log and at /alarms, the re-optimisation request, bad input."""

from fastapi.testclient import TestClient

from .conftest import history, wait_for_job


def test_monitor_job_raises_alarms_and_reports(client: TestClient):
    body = {"kind": "monitor", "task_id": 1, "hours": 0.3, "t_max_c": 50.0, "ambient_ramp_k": 2.0}
    r = client.post("/api/v1/jobs", json=body)
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    job = wait_for_job(client, job_id)
    assert job["status"] == "succeeded", job
    alarms = client.get(f"/api/v1/jobs/{job_id}/alarms").json()["alarms"]
    assert (
        alarms
        and alarms[0]["kind"] == "stabilized_above_limit"
        and alarms[0]["predicted_stabilized_c"] > 49.0
    )
    assert [e["data"] for e in history(client, job_id, "alarm")] == alarms
    samples = history(client, job_id, "monitor")
    assert samples and len(samples[-1]["data"]["stabilized_c"]) == 6
    result = client.get(f"/api/v1/jobs/{job_id}/result").json()["result"]
    assert {"alarms", "true_cross_t_h", "stabilized_estimate_error_k_at_1h"} <= set(result)
    assert result["alarm_confidence"] == 0.95
    # A finished job takes no request; an optimisation is no monitor.
    done = client.post(f"/api/v1/jobs/{job_id}/reoptimise")
    assert done.status_code == 409
    assert done.json()["detail"].startswith(f"job {job_id} has ended (succeeded); only a queued or running")


def test_monitor_job_bad_input_is_422_by_field(client: TestClient):
    for extra, field in (
        ({"hours": 0}, "body.hours"),
        ({"ramp_hours": 0}, "body.ramp_hours"),
        ({"task_id": 99}, "body.task_id"),
        ({"optimisation_job_id": 99}, "body.optimisation_job_id"),
        ({"t_max_c": 30.0}, "body.t_max_c"),
        ({"alarm_confidence": 1.0}, "body.alarm_confidence"),
    ):
        r = client.post("/api/v1/jobs", json={"kind": "monitor", "task_id": 1} | extra)
        assert r.status_code == 422, r.text
        assert [e["field"] for e in r.json()["errors"]] == [field], r.json()


def test_warmup_of_an_optimisation_job(client: TestClient):
    job_id = client.post(
        "/api/v1/jobs", json={"kind": "optimisation", "task_id": 1, "max_cycles": 12}
    ).json()["id"]
    assert wait_for_job(client, job_id)["status"] == "succeeded"
    r = client.get(f"/api/v1/jobs/{job_id}/warmup", params={"hours": 8})
    assert r.status_code == 200, r.text
    w = r.json()
    nominal, optimized = w["nominal"], w["optimized"]
    assert len(nominal["t_h"]) == 241 and len(nominal["temperature_c"][0]) == 6
    assert optimized["cycle_time_s"] < nominal["cycle_time_s"]
    # Faster cycle, hotter: its stabilised prediction is above the nominal's at the hottest point.
    assert max(optimized["stabilized_c"]) > max(nominal["stabilized_c"])
    assert len(nominal["time_constants_h"][0]) == 2 and len(nominal["time_to_within_h"]) == 6
    assert client.get(f"/api/v1/jobs/{job_id}/warmup", params={"hours": 0}).status_code == 422


def test_thermal_model_transient(client: TestClient):
    t = client.get("/api/v1/thermal-models/1/transient").json()
    assert len(t["time_constants_h"]) == 6 and all(a > b for a, b in t["time_constants_h"])
    assert all(
        lo <= tau <= hi
        for taus, cis in zip(t["time_constants_h"], t["time_constants_ci95_h"], strict=True)
        for tau, (lo, hi) in zip(taus, cis, strict=True)
    )
    assert client.get("/api/v1/thermal-models/99/transient").status_code == 404


def test_an_answer_that_is_the_uniform_derating_can_be_monitored(client: TestClient):
    """Review 18: a bzb job whose answer is the uniform derating's settings (x_best empty, outcome
    `converged` with an answer) was refused as "not a finished optimisation with a best setting",
    and its warm-up had no optimised curve."""
    import json
    from pathlib import Path

    doc = json.loads((Path(__file__).parents[1] / "core" / "data" / "twice_gripped.json").read_text())
    r = client.post("/api/v1/tasks", json=doc)
    assert r.status_code == 201, r.text
    task_id = r.json()["id"]
    body = {"kind": "optimisation", "task_id": task_id, "method": "bzb", "max_cycles": 60, "seed": 10}
    job_id = client.post("/api/v1/jobs", json=body).json()["id"]
    job = wait_for_job(client, job_id)
    assert job["status"] == "succeeded" and job["outcome"]["answer"], job
    result = client.get(f"/api/v1/jobs/{job_id}/result").json()["result"]
    assert result["answer_source"] == "uniform" and result["x_best"] == []
    warm = client.get(f"/api/v1/jobs/{job_id}/warmup", params={"hours": 1}).json()
    assert warm["optimized"] is not None
    monitor = {"kind": "monitor", "task_id": task_id, "optimisation_job_id": job_id, "hours": 0.2}
    r = client.post("/api/v1/jobs", json=monitor)
    assert r.status_code == 202, r.text
    assert wait_for_job(client, r.json()["id"])["status"] == "succeeded"


def test_the_service_takes_every_seed_the_cli_takes(client: TestClient):
    """Review 18: the CLI took seeds up to 2³² − 1, the service only up to 2³¹ − 1, so a CLI run
    could not be repeated through it. One range (thermopt_core.seeds.SEED_MAX) for both."""
    from thermopt_core.seeds import SEED_MAX

    body = {"kind": "optimisation", "task_id": 1, "max_cycles": 6, "seed": SEED_MAX}
    r = client.post("/api/v1/jobs", json=body)
    assert r.status_code == 202, r.text
    assert wait_for_job(client, r.json()["id"])["status"] == "succeeded"
    r = client.post("/api/v1/jobs", json=body | {"seed": SEED_MAX + 1})
    assert r.status_code == 422 and [e["field"] for e in r.json()["errors"]] == ["body.seed"]
