"""The REST API on a temporary store: resources, validation, errors, job lifecycle, auth, limits."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server import Settings, create_app
from thermopt_core.thermal.experiments import ExperimentSettings, run_experiments

from .conftest import history, wait_for_job


def _problem(r, status: int, field: str | None = None) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    body = r.json()
    assert body["status"] == status and body["detail"]
    if field is not None:
        assert any(e["field"] == field for e in body["errors"]), body
    return body


def test_health_and_seeded_demo_data(client: TestClient):
    h = client.get("/api/v1/health").json()
    assert h["status"] == "ok" and h["database"] == "ok" and h["max_workers"] == 2
    robots = client.get("/api/v1/robots").json()
    assert [r["id"] for r in robots] == ["rx90"]
    urdf = client.get("/api/v1/robots/rx90/urdf")
    assert urdf.headers["content-type"].startswith("application/xml") and urdf.text.count("<joint ") >= 6
    models = client.get("/api/v1/thermal-models").json()
    assert len(models) == 1 and models[0]["has_report"] and models[0]["version"] == 1
    detail = client.get(f"/api/v1/thermal-models/{models[0]['id']}").json()
    assert detail["report"]["runs"] == 100 and set(detail["report"]["parameters"]) == {"A", "B", "gamma"}
    names = [t["name"] for t in client.get("/api/v1/tasks").json()]
    assert names == ["simple", "pick_and_place", "pick_and_place_6kg", "pick_and_place_9", "load_unload"]


def test_openapi_has_stable_operation_ids(client: TestClient):
    spec = client.get("/openapi.json").json()
    ids = {op["operationId"] for path in spec["paths"].values() for op in path.values()}
    assert {"create_job", "get_job", "list_jobs", "cancel_job", "stream_job_events", "get_health"} <= ids


def test_unknown_ids_and_paths_are_404_problems(client: TestClient):
    _problem(client.get("/api/v1/jobs/999"), 404, "job_id")
    _problem(client.get("/api/v1/tasks/999"), 404, "task_id")
    _problem(client.get("/api/v1/thermal-models/999"), 404, "thermal_model_id")
    _problem(client.get("/api/v1/robots/kuka"), 404, "robot_id")
    _problem(client.get("/api/v1/jobs/999/events"), 404, "job_id")
    _problem(client.get("/api/v1/nothing"), 404)
    _problem(client.get("/api/v1/jobs/abc"), 422, "path.job_id")


def test_task_crud_and_validation(client: TestClient):
    task = {
        "name": "axis1",
        "start": [-2.0, 0, 0, 0, 0, 0],
        "cycle": [
            {"kind": "motion", "name": "out", "target": [2.0, 0, 0, 0, 0, 0]},
            {"kind": "pause", "duration_s": 0.5},
            {"kind": "motion", "name": "back", "target": [-2.0, 0, 0, 0, 0, 0]},
        ],
    }
    r = client.post("/api/v1/tasks", json=task)
    assert r.status_code == 201, r.text
    created = r.json()
    assert created["motions"] == 2 and created["revision"] == 1 and not created["builtin"]
    _problem(client.post("/api/v1/tasks", json=task), 409, "name")
    # a pose reference to nothing, and a target beyond joint 1's range, named by field
    bad = task | {"name": "bad", "cycle": [{"kind": "motion", "target": "nowhere"}]}
    _problem(client.post("/api/v1/tasks", json=bad), 422)
    far = task | {"name": "far", "cycle": [{"kind": "motion", "target": [4.0, 0, 0, 0, 0, 0]}]}
    body = _problem(client.post("/api/v1/tasks", json=far), 422)
    assert "joint" in body["detail"].lower() or "range" in body["detail"].lower()
    v = client.post("/api/v1/tasks/validate", json=far).json()
    assert v["valid"] is False and v["problems"]
    ok = client.post("/api/v1/tasks/validate", json=task).json()
    assert ok["valid"] and ok["motions"] == 2 and ok["nominal_cycle_time_s"] > 0.5
    # built-in tasks are read-only; one's own can be updated and deleted
    _problem(client.put("/api/v1/tasks/1", json=task | {"name": "x"}), 409, "task_id")
    _problem(client.delete("/api/v1/tasks/1"), 409, "task_id")
    upd = client.put(f"/api/v1/tasks/{created['id']}", json=task | {"description": "two strokes"}).json()
    assert upd["revision"] == 2 and upd["definition"]["description"] == "two strokes"
    assert client.delete(f"/api/v1/tasks/{created['id']}").status_code == 204
    _problem(client.get(f"/api/v1/tasks/{created['id']}"), 404)


def test_job_requests_are_validated_by_field(client: TestClient):
    _problem(
        client.post("/api/v1/jobs", json={"kind": "optimisation", "task_id": 1, "max_cycles": 1}),
        422,
        "body.max_cycles",
    )
    _problem(client.post("/api/v1/jobs", json={"kind": "optimisation", "task_id": 99}), 422, "body.task_id")
    _problem(
        client.post("/api/v1/jobs", json={"kind": "optimisation", "task_id": 1, "start_refinements": -1}),
        422,
        "body.start_refinements",
    )
    _problem(
        client.post("/api/v1/jobs", json={"kind": "optimisation", "task_id": 1, "t_max_c": [80, 80]}),
        422,
        "body.t_max_c",
    )
    far = _problem(
        client.post("/api/v1/jobs", json={"kind": "optimisation", "task_id": 1, "t_max_c": 150}),
        422,
        "body.t_max_c",
    )
    assert "extrapolated" in json.dumps(far)  # far above the demo model's identification runs
    _problem(
        client.post("/api/v1/jobs", json={"kind": "optimisation", "task_id": 1, "solver": "adam"}),
        422,
        "body.solver",
    )
    _problem(
        client.post("/api/v1/jobs", json={"kind": "optimisation", "task_id": 1, "bogus": 1}),
        422,
        "body.bogus",
    )
    _problem(client.post("/api/v1/jobs", json={"kind": "teleport"}), 422)
    _problem(
        client.post("/api/v1/jobs", json={"kind": "identification", "source": "dataset"}),
        422,
        "body.dataset_id",
    )
    _problem(
        client.post("/api/v1/jobs", content=b"{not json", headers={"content-type": "application/json"}), 422
    )
    _problem(client.get("/api/v1/jobs", params={"status": "sleeping"}), 422, "query.status")
    assert client.get("/api/v1/jobs").json()["total"] == 0  # nothing was queued by bad requests


def test_optimisation_job_lifecycle(client: TestClient):
    r = client.post("/api/v1/jobs", json={"kind": "optimisation", "task_id": 1, "max_cycles": 12})
    assert r.status_code == 202 and r.headers["location"] == f"/api/v1/jobs/{r.json()['id']}"
    job_id = r.json()["id"]
    assert r.json()["status"] in ("queued", "running")
    assert "task" not in r.json()["spec"] and r.json()["spec"]["task_name"] == "simple"
    job = wait_for_job(client, job_id)
    assert job["status"] == "succeeded", job
    assert job["cycles"] == 12 and job["progress"] == 1.0
    events = history(client, job_id)
    assert [e["seq"] for e in events] == list(range(1, len(events) + 1))
    cycles = [e["data"] for e in events if e["kind"] == "cycle"]
    assert [c["cycle"] for c in cycles] == list(range(12))
    statuses = [e["data"]["status"] for e in events if e["kind"] == "status"]
    assert statuses == ["queued", "running", "succeeded"]
    assert events[-1]["kind"] == "status"
    meta = next(e["data"] for e in events if e["kind"] == "meta")
    assert meta["max_cycles"] == 12 and meta["confidence"] == 0.95 and meta["baseline"] == "uniform"
    # The uniform derating runs first (one factor), then the method continues on the same cell.
    assert cycles[0]["problem"] == "uniform" and len(cycles[0]["x"]) == 1
    assert all(len(c["x"]) == len(meta["labels"]) for c in cycles if c["problem"] == "bzb")
    assert [c["phase"] for c in cycles[:4]] == ["nominal"] * 4
    result = client.get(f"/api/v1/jobs/{job_id}/result").json()
    res = result["result"]
    assert res["optimized_cycle_time_s"] < res["nominal_cycle_time_s"]
    assert res["optimized_cycle_time_s"] <= res["uniform_cycle_time_s"] and res["gain_over_uniform"] >= 0
    names = meta["constraint_names"]
    assert all(len(c["noise_allowance"]) == len(names) == len(c["constraints"]) for c in cycles)
    assert res["status"] in ("converged", "budget") and res["confidence"] == 0.95
    cost = res["confidence_cost"]  # what the confidence costs, stated by the run
    assert cost["confidence"] == 0.95 and cost["at_confidence_s"] > 0 and cost["cost"] is not None
    assert 0 < res["gain"] < 1 and res["descriptors"]
    best = cycles[res["best_cycle"]]
    assert best["expected_cycle_time_s"] == res["optimized_cycle_time_s"] and not best["events"]
    assert len(res["predicted_upper_c"]) == len(res["t_max_c"])
    assert res["best_predicted_temperature_c"] == best["predicted_temperature_c"]
    exp = client.get(result["exports"]["json"])
    assert exp.status_code == 200 and json.loads(exp.text)["result"]["gain"] == pytest.approx(res["gain"])
    csv = client.get(result["exports"]["csv"])
    assert csv.headers["content-type"].startswith("text/csv") and csv.text.startswith("motion,t_s,q1_rad")
    traj = client.get(f"/api/v1/jobs/{job_id}/trajectories").json()
    at_best = res["measured_at_best"]
    assert traj["nominal"]["cycle"] == 0 and at_best["min"] <= traj["best"]["cycle_time_s"] <= at_best["max"]
    q = np.asarray(traj["best"]["q_rad"])
    assert q.shape == (len(traj["best"]["t_s"]), 6)
    _problem(client.post(f"/api/v1/jobs/{job_id}/cancel"), 409, "job_id")
    listed = client.get("/api/v1/jobs").json()
    assert listed["total"] == 1 and listed["items"][0]["id"] == job_id


def test_idempotency_key_returns_the_same_job(client: TestClient):
    body = {"kind": "optimisation", "task_id": 1, "max_cycles": 6}
    a = client.post("/api/v1/jobs", json=body, headers={"Idempotency-Key": "plc-42"})
    b = client.post("/api/v1/jobs", json=body, headers={"Idempotency-Key": "plc-42"})
    assert a.status_code == b.status_code == 202
    assert a.json()["id"] == b.json()["id"] and b.headers["idempotent-replayed"] == "true"
    _problem(
        client.post("/api/v1/jobs", json=body | {"max_cycles": 7}, headers={"Idempotency-Key": "plc-42"}),
        422,
        "header.Idempotency-Key",
    )
    assert client.get("/api/v1/jobs").json()["total"] == 1
    wait_for_job(client, a.json()["id"])


def test_cancel_running_and_queued_jobs(tmp_path):
    settings = Settings(data_dir=tmp_path / "data", viewer_enabled=False, max_workers=1)
    with TestClient(create_app(settings)) as client:
        slow = {"kind": "optimisation", "task_id": 1, "max_cycles": 200, "pace_s": 0.3}
        running = client.post("/api/v1/jobs", json=slow).json()["id"]
        queued = client.post("/api/v1/jobs", json=slow).json()["id"]
        wait_for_job(client, running, statuses={"running"})
        # the second waits: one worker at a time
        assert client.get(f"/api/v1/jobs/{queued}").json()["status"] == "queued"
        c = client.post(f"/api/v1/jobs/{queued}/cancel")
        assert c.status_code == 202 and c.json()["status"] == "cancelled"
        deadline = time.monotonic() + 60
        while client.get(f"/api/v1/jobs/{running}").json()["cycles"] < 3:
            assert time.monotonic() < deadline, "the running job made no 3 cycles in 60 s"
            time.sleep(0.05)
        client.post(f"/api/v1/jobs/{running}/cancel")
        job = wait_for_job(client, running, timeout_s=30)
        assert job["status"] == "cancelled" and job["cycles"] < 200
        # (the uniform answer may stand beside it, which the reason then says)
        assert job["result"]["stop_reason"].startswith("cancelled")
        events = history(client, running)
        assert events[-1]["data"]["status"] == "cancelled"
        assert [e["data"]["cycle"] for e in events if e["kind"] == "cycle"] == list(range(job["cycles"]))


def test_write_token_is_enforced(tmp_path):
    settings = Settings(data_dir=tmp_path / "data", viewer_enabled=False, api_token="s3cret")
    with TestClient(create_app(settings)) as client:
        body = {"kind": "optimisation", "task_id": 1, "max_cycles": 6}
        r = client.post("/api/v1/jobs", json=body)
        _problem(r, 401, "header.Authorization")
        assert r.headers["www-authenticate"].startswith("Bearer")
        _problem(client.post("/api/v1/jobs", json=body, headers={"Authorization": "Bearer nope"}), 401)
        _problem(client.delete("/api/v1/tasks/1"), 401)
        assert client.get("/api/v1/tasks").status_code == 200  # reads stay open
        ok = client.post("/api/v1/jobs", json=body, headers={"Authorization": "Bearer s3cret"})
        assert ok.status_code == 202
        wait_for_job(client, ok.json()["id"])


def test_request_bodies_are_bounded(tmp_path):
    settings = Settings(data_dir=tmp_path / "data", viewer_enabled=False, max_body_bytes=4096)
    with TestClient(create_app(settings)) as client:
        big = {"name": "x" * 10, "format": "csv", "content": "a" * 10_000}
        _problem(client.post("/api/v1/datasets", json=big), 413, "body")
        assert client.get("/api/v1/health").status_code == 200


def test_dataset_import_identification_and_model_export(client: TestClient):
    bad = client.post("/api/v1/datasets", json={"name": "junk", "format": "csv", "content": "run,foo\n1,2\n"})
    _problem(bad, 422, "body.content")
    ds = run_experiments(ExperimentSettings(n_runs=20, seed=3)).dataset
    r = client.post("/api/v1/datasets", json={"name": "bench 3", "format": "csv", "content": ds.to_csv()})
    assert r.status_code == 201, r.text
    dataset = r.json()
    assert dataset["runs"] == 20
    job = client.post(
        "/api/v1/jobs", json={"kind": "identification", "source": "dataset", "dataset_id": dataset["id"]}
    ).json()
    done = wait_for_job(client, job["id"])
    assert done["status"] == "succeeded", done
    res = done["result"]
    assert res["version"] == 2 and res["runs"] == 20  # the seeded model is version 1 of "rx90"
    model = client.get(f"/api/v1/thermal-models/{res['thermal_model_id']}").json()
    assert model["report"]["runs"] == 20 and model["source_job_id"] == job["id"]
    # export, then import under another name: the same numbers, a new version line
    exported = client.get(f"/api/v1/thermal-models/{res['thermal_model_id']}/export")
    assert "attachment" in exported.headers["content-disposition"]
    imported = client.post("/api/v1/thermal-models", json={"name": "bench", "model": exported.json()})
    assert imported.status_code == 201 and imported.json()["version"] == 1
    np.testing.assert_array_equal(imported.json()["model"]["A"], model["model"]["A"])
    _problem(
        client.post("/api/v1/thermal-models", json={"name": "b", "model": {"A": [[1]]}}),
        422,
        "body.model.schema",
    )


def _edited_model(edit) -> dict:
    from thermopt_core.thermal.defaults import default_thermal_model

    d = json.loads(json.dumps(default_thermal_model().to_dict()))
    edit(d)
    return d


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda d: d["A"]["value"][0].__setitem__(0, -1.0), "body.model.A[0][0]"),
        (lambda d: d["B"]["value"][2].__setitem__(3, -0.5), "body.model.B[2][3]"),
        (lambda d: d["A"]["value"][0].__setitem__(0, 1e300), "body.model.A"),
        (lambda d: d["gamma"]["value"].__setitem__(1, -100.0), "body.model.gamma[1]"),
        (lambda d: d["t_amb"]["value"].__setitem__(0, -300.0), "body.model.t_amb[0]"),
        (lambda d: d["t_max"]["value"].__setitem__(0, 1e6), "body.model.t_max[0]"),
        (lambda d: d["point_names"].__setitem__(1, d["point_names"][0]), "body.model.point_names"),
        (lambda d: d.__setitem__("n_joints", 7), "body.model.n_joints"),
        (lambda d: d.__setitem__("n_joints", True), "body.model.n_joints"),
        (lambda d: d["A"].__setitem__("unit", "K/W"), "body.model.A"),
        (lambda d: d.__setitem__("comment", "x"), "body.model.comment"),
        # review 16b: a 400-digit integer was a 500 (OverflowError); strings and booleans were converted
        (lambda d: d["A"]["value"][0].__setitem__(0, int("9" * 400)), "body.model.A[0][0]"),
        (lambda d: d["gamma"]["value"].__setitem__(0, True), "body.model.gamma[0]"),
        (lambda d: d["t_max"]["value"].__setitem__(0, "80"), "body.model.t_max[0]"),
        (lambda d: d["A"]["value"][0].pop(), "body.model.A"),
    ],
)
def test_an_imported_model_no_motor_could_have_is_refused_by_field(client: TestClient, edit, field):
    """Review 16: A = −1, T_amb = −300 °C, T_max = 1e6 °C, A = 1e300 … were stored (201), and the
    newest model is every job's default: a bzb job then called its answer feasible at 119 °C true
    against T_max 72 (J1 predicted at −7620 °C)."""
    before = len(client.get("/api/v1/thermal-models").json())
    r = client.post("/api/v1/thermal-models", json={"name": "attack", "model": _edited_model(edit)})
    _problem(r, 422, field)
    assert len(client.get("/api/v1/thermal-models").json()) == before  # nothing stored


def test_a_model_identified_from_an_outlier_is_stored_but_not_the_default(client: TestClient):
    """Review 16: one run read 900 °C at J2 (R² 0.10 there) and the model became every job's
    default; the next job burnt 40 cycles to `infeasible`. Now the default is the newest model whose
    fit explains ≥ 90 % of every point's variance; a job may still name the poor one."""
    from dataclasses import replace

    ds = run_experiments(ExperimentSettings(n_runs=20, seed=3)).dataset
    t = ds.t_meas_c.copy()
    t[4, 1] = 240.0  # a plausible reading, but an outlier
    r = client.post(
        "/api/v1/datasets",
        json={"name": "outlier", "format": "csv", "content": replace(ds, t_meas_c=t).to_csv()},
    )
    assert r.status_code == 201, r.text
    job = client.post(
        "/api/v1/jobs", json={"kind": "identification", "source": "dataset", "dataset_id": r.json()["id"]}
    ).json()
    done = wait_for_job(client, job["id"])
    assert done["status"] == "succeeded", done
    poor = done["result"]["thermal_model_id"]
    assert client.get(f"/api/v1/thermal-models/{poor}").json()["report"]["r2"][1] < 0.9
    # Its export carries the fit's R² (provenance): imported again, it is still nobody's default.
    exported = client.get(f"/api/v1/thermal-models/{poor}/export").json()
    assert exported["provenance"]["fit_r2"][1] < 0.9
    again = client.post("/api/v1/thermal-models", json={"name": "laundered", "model": exported})
    assert again.status_code == 201, again.text
    opt = {"kind": "optimisation", "task_id": 1, "max_cycles": 6}
    posted = client.post("/api/v1/jobs", json=opt)
    assert posted.status_code == 202, posted.text
    default = client.get(f"/api/v1/jobs/{posted.json()['id']}").json()
    assert default["spec"]["thermal_model_id"] not in (None, poor, again.json()["id"]), default["spec"]
    named = client.post("/api/v1/jobs", json=opt | {"thermal_model_id": poor}).json()
    named = client.get(f"/api/v1/jobs/{named['id']}").json()
    assert named["spec"]["thermal_model_id"] == poor
    for j in (default, named):
        client.post(f"/api/v1/jobs/{j['id']}/cancel")


def test_simulated_identification_job_adds_a_model_version(client: TestClient):
    r = client.post("/api/v1/jobs", json={"kind": "identification", "runs": 20, "seed": 11, "t_max_c": 75})
    assert r.status_code == 202
    done = wait_for_job(client, r.json()["id"])
    assert done["status"] == "succeeded", done
    phases = [e["data"]["phase"] for e in history(client, done["id"], kind="progress")]
    assert phases[0].startswith("running the simulated campaign") and len(phases) == 2
    model = client.get(f"/api/v1/thermal-models/{done['result']['thermal_model_id']}").json()
    assert (model["name"], model["version"]) == ("rx90", 2)
    assert model["model"]["t_max"]["value"] == [75.0] * len(model["model"]["point_names"])
    # The campaign is designed for that T_max (its targeted batches run near it).
    from server.jobs.worker import campaign_settings

    settings = campaign_settings({"runs": 20, "seed": 11, "t_max_c": 75.0})
    assert (settings.n_runs, settings.seed, settings.t_max_c) == (20, 11, 75.0)
    assert model["report"]["runs"] == 20 and all(r2 > 0.5 for r2 in model["report"]["r2"])
    # the seeded version 1 is still there, unchanged
    assert client.get("/api/v1/thermal-models").json()[0]["version"] == 1


def test_api_docs_are_served_without_a_cdn(client: TestClient):
    html = client.get("/docs").text
    assert "/vendor/swagger-ui/swagger-ui-bundle.js" in html and "cdn." not in html
    assert client.get("/vendor/swagger-ui/swagger-ui-bundle.js").status_code == 200
    assert client.get("/vendor/swagger-ui/swagger-ui.css").status_code == 200


@pytest.mark.parametrize(
    "method, url, body, field",
    [
        ("GET", "/api/v1/jobs/99999999999999999999", None, "path.job_id"),
        ("GET", "/api/v1/jobs?offset=99999999999999999999", None, "query.offset"),
        ("GET", "/api/v1/jobs/1/history?after=99999999999999999999", None, "query.after"),
        ("GET", "/api/v1/thermal-models/0", None, "path.thermal_model_id"),
        ("GET", "/api/v1/datasets/99999999999999999999", None, "path.dataset_id"),
        ("POST", "/api/v1/jobs", {"kind": "optimisation", "task_id": 2**64}, "body.task_id"),
        ("POST", "/api/v1/viewer/replay", {"job_id": 2**70}, "body.job_id"),
    ],
)
def test_ids_beyond_sqlite_integers_are_422_not_500(client: TestClient, method, url, body, field):
    _problem(client.request(method, url, json=body), 422, field)


def test_wrong_methods_on_api_paths_are_405_with_allow(client: TestClient):
    r = client.get("/api/v1/viewer/replay")
    assert r.status_code == 405 and r.headers["allow"] == "POST"
    r = client.delete("/api/v1/jobs")
    assert r.status_code == 405 and set(r.headers["allow"].split(", ")) == {"GET", "POST"}
    _problem(client.get("/api/v1/nothing/here"), 404)
    spec = client.get("/openapi.json").json()
    responses = spec["paths"]["/api/v1/jobs/{job_id}"]["get"]["responses"]
    assert "application/problem+json" in responses["404"]["content"]
    assert "application/problem+json" in responses["422"]["content"]


def test_demo_job_is_queued_on_first_start_only(tmp_path):
    settings = Settings(data_dir=tmp_path / "data", viewer_enabled=False, demo_job=True)
    with TestClient(create_app(settings)) as client:
        jobs = client.get("/api/v1/jobs").json()
        assert jobs["total"] == 1 and jobs["items"][0]["label"].startswith("demo")
        # (a 60-cycle demo: minutes on a loaded 2-core machine)
        assert wait_for_job(client, jobs["items"][0]["id"], timeout_s=600)["status"] == "succeeded"
    with TestClient(create_app(settings)) as client:  # a restart seeds nothing more
        assert client.get("/api/v1/jobs").json()["total"] == 1


def test_non_finite_numbers_are_refused_by_field(client: TestClient):
    task = {
        "name": "inf",
        "start": [0, 0, 0, 0, 0, 0],
        "cycle": [
            {"kind": "pause", "duration_s": "__INF__"},
            {"kind": "motion", "target": [1, 0, 0, 0, 0, 0]},
        ],
    }
    raw = json.dumps(task).replace('"__INF__"', "Infinity")
    r = client.post("/api/v1/tasks", content=raw, headers={"content-type": "application/json"})
    body = _problem(r, 422)
    assert any(e["field"].startswith("body.cycle[0]") for e in body["errors"]), body
    nan = '{"kind": "optimisation", "task_id": 1, "t_max_c": NaN}'
    body = _problem(
        client.post("/api/v1/jobs", content=nan, headers={"content-type": "application/json"}), 422
    )
    assert {e["field"] for e in body["errors"]} == {"body.t_max_c"}
    assert client.get("/api/v1/jobs").status_code == 200


def test_job_kind_is_required_and_idempotency_keys_are_not_empty(client: TestClient):
    _problem(client.post("/api/v1/jobs", json={"task_id": 1}), 422)
    body = {"kind": "optimisation", "task_id": 1, "max_cycles": 6}
    _problem(
        client.post("/api/v1/jobs", json=body, headers={"Idempotency-Key": ""}), 422, "header.idempotency-key"
    )


def test_chunked_bodies_over_the_limit_are_413(tmp_path):
    settings = Settings(data_dir=tmp_path / "data", viewer_enabled=False, max_body_bytes=2048)
    with TestClient(create_app(settings)) as client:

        def chunks():
            for _ in range(10):
                yield b" " * 1000

        r = client.post("/api/v1/datasets", content=chunks(), headers={"content-type": "application/json"})
        _problem(r, 413)
