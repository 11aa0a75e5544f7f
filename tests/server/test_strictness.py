"""Strict reading of what a request says (review 16 #8): headers, path ids, labels, task names,
JSON bodies. Each is a 4xx problem naming what is wrong, never a silent reading of something else."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient

JSON = {"content-type": "application/json"}


def _problem(r, status: int, field: str | None = None) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    body = r.json()
    if field is not None:
        assert any(e["field"] == field for e in body["errors"]), body
    return body


@pytest.mark.parametrize("value", ["-5", "9" * 40, str(2**53), "+3", "3_000", "٣".encode(), " "])
def test_last_event_id_is_checked_like_after(client: TestClient, value: str | bytes) -> None:
    """Before: -5 replayed from the start and 40 digits streamed on (clamped); now 422 like ?after=."""
    body = _problem(
        client.get("/api/v1/events", headers={"Last-Event-ID": value}), 422, "header.Last-Event-ID"
    )
    assert "Last-Event-ID" in body["detail"]


def test_last_event_id_bounds_are_named(client: TestClient) -> None:
    low = _problem(client.get("/api/v1/events", headers={"Last-Event-ID": "-1"}), 422, "header.Last-Event-ID")
    assert "non-negative" in low["detail"]
    high = _problem(client.get("/api/v1/events", headers={"Last-Event-ID": str(2**53)}), 422)
    assert str(2**53 - 1) in high["detail"]


@pytest.mark.parametrize("raw", ["1%20", "1.0", "1.5", "+1", "1e0", "%201", "0x1", "-1"])
def test_path_ids_are_digits_only(client: TestClient, raw: str) -> None:
    """``/tasks/1%20`` and ``/jobs/1.0`` used to reach task / job 1."""
    _problem(client.get(f"/api/v1/tasks/{raw}"), 422, "path.task_id")
    _problem(client.put(f"/api/v1/tasks/{raw}", json={}), 422, "path.task_id")
    _problem(client.post(f"/api/v1/jobs/{raw}/cancel"), 422, "path.job_id")
    _problem(client.get(f"/api/v1/thermal-models/{raw}"), 422, "path.thermal_model_id")


@pytest.mark.parametrize("raw", ["01", "007", "00", "0001"])
def test_path_ids_with_a_leading_zero_are_refused(client: TestClient, raw: str) -> None:
    """``/tasks/01`` used to reach task 1: one resource, one URL."""
    for r, field in (
        (client.get(f"/api/v1/tasks/{raw}"), "path.task_id"),
        (client.put(f"/api/v1/tasks/{raw}", json={}), "path.task_id"),
        (client.delete(f"/api/v1/tasks/{raw}"), "path.task_id"),
        (client.get(f"/api/v1/jobs/{raw}"), "path.job_id"),
        (client.post(f"/api/v1/jobs/{raw}/cancel"), "path.job_id"),
        (client.get(f"/api/v1/thermal-models/{raw}"), "path.thermal_model_id"),
        (client.get(f"/api/v1/datasets/{raw}"), "path.dataset_id"),
    ):
        body = _problem(r, 422, field)
        message = next(e["message"] for e in body["errors"] if e["field"] == field)
        assert "leading zero" in message, body
    assert client.get("/api/v1/tasks/1").status_code == 200  # task 1 itself is untouched
    assert client.get("/api/v1/tasks/10").status_code == 404  # a zero inside is a digit like any other
    hint = _problem(client.get("/api/v1/tasks/01"), 422, "path.task_id")["errors"][0]["message"]
    assert hint == "expected an id with no leading zero (write 1)"


def test_plain_ids_still_work(client: TestClient) -> None:
    assert client.get("/api/v1/tasks/1").status_code == 200
    assert client.get("/api/v1/thermal-models/1").status_code == 200
    _problem(client.get("/api/v1/tasks/0"), 422, "path.task_id")
    _problem(client.get("/api/v1/tasks/999"), 404, "task_id")


@pytest.mark.parametrize("kind", ["optimisation", "identification", "monitor"])
@pytest.mark.parametrize("label", ["a\x00b", "two\nlines", "tab\there", "esc\x1b[31m", "del\x7f"])
def test_job_labels_refuse_control_characters(client: TestClient, kind: str, label: str) -> None:
    body = {"kind": kind, "label": label} | ({} if kind == "identification" else {"task_id": 1})
    problem = _problem(client.post("/api/v1/jobs", json=body), 422, "body.label")
    assert "control characters" in problem["detail"]
    assert client.get("/api/v1/jobs").json()["total"] == 0


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ({"task_id": "1"}, "body.task_id"),
        ({"hours": "8"}, "body.hours"),
        ({"hours": True}, "body.hours"),
        ({"reoptimise": 1}, "body.reoptimise"),
    ],
)
def test_monitor_jobs_are_read_as_strictly_as_the_other_kinds(
    client: TestClient, extra: dict, field: str
) -> None:
    """A monitor job took "1" for task 1 and true for 1 h; the other kinds' schemas were strict already."""
    body = _problem(client.post("/api/v1/jobs", json={"kind": "monitor", "task_id": 1} | extra), 422, field)
    assert [e["field"] for e in body["errors"]] == [field], body
    assert client.get("/api/v1/jobs").json()["total"] == 0


@pytest.mark.parametrize(
    ("kind", "extra", "field"),
    [
        ("optimisation", {"task_id": 1, "max_cycles": 2}, "body.max_cycles"),
        ("optimisation", {"task_id": 1, "confidence": 0.2}, "body.confidence"),  # a model validator's
        ("optimisation", {"task_id": 1, "solver": "guess"}, "body.solver"),
        ("identification", {"runs": 1}, "body.runs"),
        ("identification", {"source": "dataset"}, "body.dataset_id"),
        ("monitor", {"task_id": 1, "hours": 0}, "body.hours"),
        ("monitor", {"task_id": 1, "alarm_confidence": 1.0}, "body.alarm_confidence"),
        ("monitor", {"task_id": 1, "colour": "red"}, "body.colour"),
        ("monitor", {}, "body.task_id"),
    ],
)
def test_job_errors_name_the_field_as_the_client_wrote_it(
    client: TestClient, kind: str, extra: dict, field: str
) -> None:
    """Issue 14: monitor fields were reported as body.monitor.hours (pydantic's union tag); every
    kind's field is now body.<field>, as in the request, with no kind in between."""
    body = _problem(client.post("/api/v1/jobs", json={"kind": kind} | extra), 422)
    fields = [e["field"] for e in body["errors"]]
    assert fields == [field], body
    assert body["detail"].startswith(f"{field}: "), body
    assert not any(f".{k}" in body["detail"] for k in ("optimisation", "identification", "monitor")), body


def test_a_printable_label_is_kept(client: TestClient) -> None:
    r = client.post("/api/v1/jobs", json={"kind": "identification", "runs": 13, "label": "ligne 3 · été"})
    assert r.status_code == 202, r.text
    assert r.json()["label"] == "ligne 3 · été"
    client.post(f"/api/v1/jobs/{r.json()['id']}/cancel")


def _task(client: TestClient, name: str) -> dict:
    return client.get("/api/v1/tasks/1").json()["definition"] | {"name": name}


@pytest.mark.parametrize("name", ["SIMPLE", "Simple", "sImPlE"])
def test_task_names_differing_only_by_case_collide(client: TestClient, name: str) -> None:
    body = _problem(client.post("/api/v1/tasks", json=_task(client, name)), 409, "name")
    assert "collides with task 1 ('simple')" in body["detail"] and "ignoring case" in body["detail"]


@pytest.mark.parametrize("name", ["simple ", " simple", "mine\u00a0", "\u2003mine"])
def test_task_names_with_surrounding_whitespace_are_refused(client: TestClient, name: str) -> None:
    body = _problem(client.post("/api/v1/tasks", json=_task(client, name)), 422, "body.name")
    assert "whitespace" in body["detail"]


def test_a_task_may_change_the_case_of_its_own_name_but_not_take_anothers(client: TestClient) -> None:
    r = client.post("/api/v1/tasks", json=_task(client, "mine"))
    assert r.status_code == 201, r.text
    task_id = r.json()["id"]
    renamed = client.put(f"/api/v1/tasks/{task_id}", json=_task(client, "Mine"))
    assert renamed.status_code == 200 and renamed.json()["name"] == "Mine"
    body = _problem(client.put(f"/api/v1/tasks/{task_id}", json=_task(client, "PICK_AND_PLACE")), 409, "name")
    assert "pick_and_place" in body["detail"]
    _problem(client.post("/api/v1/tasks", json=_task(client, "mine")), 409, "name")  # collides with Mine
    _problem(client.post("/api/v1/tasks", json=_task(client, "Mine")), 409, "name")  # the same name


def test_reoptimising_a_job_that_is_not_a_monitor_says_why(client: TestClient) -> None:
    r = client.post("/api/v1/jobs", json={"kind": "identification", "runs": 13})
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    body = _problem(client.post(f"/api/v1/jobs/{job_id}/reoptimise"), 409, "job_id")
    expected = f"job {job_id} is an identification job; only monitor jobs can be re-optimised"
    assert body["detail"].startswith(expected), body
    assert body["errors"][0]["message"] == body["detail"]  # a sentence, not just "identification"
    alarms = _problem(client.get(f"/api/v1/jobs/{job_id}/alarms"), 409, "job_id")
    assert alarms["detail"] == f"job {job_id} is an identification job; only monitor jobs raise alarms"
    client.post(f"/api/v1/jobs/{job_id}/cancel")


@pytest.mark.parametrize(
    ("path", "raw", "field"),
    [
        ("/api/v1/jobs", '{"kind": "identification", "runs": 13, "runs": 14}', "body.runs"),
        (
            "/api/v1/tasks/validate",
            '{"name": "a", "name": "b", "start": [0,0,0,0,0,0], "cycle": []}',
            "body.name",
        ),
        (
            "/api/v1/tasks",
            '{"name": "u", "start": [0,0,0,0,0,0],'
            ' "cycle": [{"kind": "pause", "duration_s": 1, "duration_s": 2}]}',
            "body.cycle[0].duration_s",
        ),
    ],
)
def test_duplicate_json_keys_are_a_422_naming_the_key(
    client: TestClient, path: str, raw: str, field: str
) -> None:
    body = _problem(client.post(path, content=raw, headers=JSON), 422, field)
    key = field.rsplit(".", 1)[-1]
    assert f"the key {key!r} appears twice" in body["detail"]


def test_a_task_with_a_duplicate_key_is_not_stored(client: TestClient) -> None:
    """review/fuzz.py: {"name": "u_dupA", "name": "u_dupB", ...} was stored as u_dupB."""
    raw = json.dumps(_task(client, "u_dupA")).replace(
        '"name": "u_dupA"', '"name": "u_dupA", "name": "u_dupB"', 1
    )
    _problem(client.post("/api/v1/tasks", content=raw, headers=JSON), 422, "body.name")
    assert "u_dupB" not in {t["name"] for t in client.get("/api/v1/tasks").json()}


@pytest.mark.parametrize("digits", ["1" + "0" * 4999, "-" + "7" * 5000])
def test_an_integer_too_long_to_read_is_a_422_naming_it(client: TestClient, digits: str) -> None:
    """It was a 400 "There was an error parsing the body", naming nothing."""
    raw = '{"kind": "identification", "runs": ' + digits + "}"
    body = _problem(client.post("/api/v1/jobs", content=raw, headers=JSON), 422, "body")
    assert "a number with 5000 digits" in body["detail"], body


def test_ordinary_json_bodies_still_read(client: TestClient) -> None:
    """Long-but-readable numbers reach the field checks; nested equal keys in different objects are fine."""
    raw = '{"kind": "identification", "runs": ' + "9" * 400 + "}"
    _problem(client.post("/api/v1/jobs", content=raw, headers=JSON), 422, "body.runs")
    task = _task(client, "nested")
    task["cycle"] = [
        {"kind": "pause", "duration_s": 0.5, "name": "a"},
        {"kind": "pause", "duration_s": 0.5, "name": "b"},
    ]
    v = client.post("/api/v1/tasks/validate", json=task)
    assert v.status_code == 200, v.text
