"""A battery of bad input (>= 200 cases): every answer a 4xx problem, never a 5xx or a traceback."""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from server import Settings, create_app

JSON = {"content-type": "application/json"}

NASTY_VALUES = [
    None,
    True,
    False,
    "4",
    "",
    "\x00",
    "x" * 100_000,
    -1,
    0,
    1e308,
    -1e308,
    1e-300,
    2**64,
    -(2**63) - 1,
    [],
    {},
    [[[[[]]]]],
    {"a": {"b": {"c": {}}}},
]

JOB_FIELDS = ["task_id", "method", "penalty", "solver", "t_max_c", "max_cycles", "seed", "pace_s", "cell"]
TASK_MUTATIONS = [
    ("name", None),
    ("name", 5),
    ("name", "a\x00b"),
    ("name", "x" * 1000),
    ("start", "nowhere"),
    ("start", [0, 0, 0]),
    ("start", [True] * 6),
    ("start", ["0"] * 6),
    ("cycle", []),
    ("cycle", "motion"),
    ("cycle", [{"kind": "teleport"}]),
    ("cycle", [{"kind": "pause", "duration_s": -1}]),
    ("cycle", [{"kind": "pause", "duration_s": 1e308}]),
    ("cycle", [{"kind": "plc_wait", "mean_s": "1"}]),
    ("cycle", [{"kind": "motion", "target": [9, 9, 9, 9, 9, 9]}]),
    ("poses", {"a": [0, 0, 0, 0, 0]}),
    ("poses", {"\x00": [0] * 6}),
    ("poses", [1, 2]),
    ("description", 7),
    ("robot", "ur5"),
    ("extra_field", 1),
]


@pytest.fixture(scope="module")
def client(tmp_path_factory) -> Iterator[TestClient]:
    data = Path(tmp_path_factory.mktemp("bad")) / "data"
    settings = Settings(data_dir=data, viewer_enabled=False, max_workers=1, allowed_hosts="testserver")
    with TestClient(create_app(settings)) as c:
        yield c


def _check(r) -> None:
    assert r.status_code < 500, (r.status_code, r.text[:500])
    if r.status_code >= 400:
        assert r.headers["content-type"].startswith(("application/problem+json", "text/plain")), r.headers
        if r.headers["content-type"].startswith("application/problem+json"):
            body = r.json()
            assert body["status"] == r.status_code and body["detail"]
            if r.status_code == 422:
                assert body["errors"] and all(e["field"] for e in body["errors"])


@pytest.mark.parametrize(("field", "value"), list(itertools.product(JOB_FIELDS, NASTY_VALUES)))
def test_job_fields(client, field, value):
    body = {"kind": "optimisation", "task_id": 1, "max_cycles": 6} | {field: value}
    r = client.post("/api/v1/jobs", json=body)
    _check(r)
    if r.status_code == 202:  # a legitimate value: do not leave it computing
        client.post(f"/api/v1/jobs/{r.json()['id']}/cancel", json={})


@pytest.mark.parametrize(("field", "value"), TASK_MUTATIONS)
@pytest.mark.parametrize("endpoint", ["/api/v1/tasks", "/api/v1/tasks/validate", "/api/v1/tasks/1"])
def test_task_definitions(client, endpoint, field, value):
    task = client.get("/api/v1/tasks/1").json()["definition"] | {"name": "bad-input"}
    task[field] = value
    method = "PUT" if endpoint.endswith("/1") else "POST"
    r = client.request(method, endpoint, json=task)
    _check(r)
    assert r.status_code in (200, 409, 422), r.text
    if endpoint.endswith("validate"):
        assert r.status_code == 200 and not r.json()["valid"]


RAW_BODIES = [
    b"",
    b"{",
    b"null",
    b"[]",
    b'"string"',
    b"1e999",
    b"NaN",
    b'{"a": NaN}',
    b"\xff\xfe\xfd",
    b"[" * 50_000 + b"]" * 50_000,
    b'{"a":' * 20_000 + b"1" + b"}" * 20_000,
    b'{"kind": "optimisation", "task_id": 1, "task_id": "x"}',
]
RAW_ENDPOINTS = [
    ("POST", "/api/v1/jobs"),
    ("POST", "/api/v1/tasks"),
    ("POST", "/api/v1/tasks/validate"),
    ("PUT", "/api/v1/tasks/1"),
    ("POST", "/api/v1/datasets"),
    ("POST", "/api/v1/thermal-models"),
    ("POST", "/api/v1/viewer/replay"),
    ("POST", "/api/v1/jobs/1/cell/measurements"),
]


@pytest.mark.parametrize(("method", "path"), RAW_ENDPOINTS)
@pytest.mark.parametrize("raw", RAW_BODIES, ids=range(len(RAW_BODIES)))
def test_raw_bodies(client, method, path, raw):
    _check(client.request(method, path, content=raw, headers=JSON))


PATHS = [
    "/api/v1/jobs/0",
    "/api/v1/jobs/-1",
    "/api/v1/jobs/abc",
    "/api/v1/jobs/99999999999999999999999",
    "/api/v1/jobs/9223372036854775807/history",
    "/api/v1/jobs/1/history?after=-1",
    "/api/v1/jobs/1/history?limit=0",
    "/api/v1/jobs/1/history?kind=nope",
    "/api/v1/jobs?status=done",
    "/api/v1/jobs?limit=100000",
    "/api/v1/jobs?offset=-5",
    "/api/v1/jobs/1/result/export.exe",
    "/api/v1/tasks/0",
    "/api/v1/tasks/%00",
    "/api/v1/datasets/0",
    "/api/v1/datasets/123456",
    "/api/v1/thermal-models/0",
    "/api/v1/thermal-models/1e3",
    "/api/v1/robots/%00",
    "/api/v1/robots/nope/urdf",
    "/api/v1/nothing",
    "/api/v1/jobs/1/cell/next-cycle",
]


@pytest.mark.parametrize("path", PATHS)
def test_bad_paths_and_queries(client, path):
    r = client.get(path)
    _check(r)
    assert 400 <= r.status_code < 500 or r.status_code in (200, 204), r.text


@pytest.mark.parametrize(
    "body",
    [
        {"name": "m", "model": {}},
        {"name": "m", "model": {"schema": "thermopt.thermal_model/1", "A": "x"}},
        {"name": "m", "model": {"schema": "thermopt.thermal_model/1", "A": [[True]]}},
        {"name": "m", "model": {"schema": "thermopt.thermal_model/1", "point_names": 5}},
        {"name": "m", "model": []},
        {"name": "\x00", "model": {}},
        {"name": "m", "robot_id": "nope", "model": {}},
        {"name": "m", "model": {"schema": "thermopt.thermal_model/1", "A": {"value": [[1e308] * 6]}}},
    ],
)
def test_thermal_model_imports(client, body):
    r = client.post("/api/v1/thermal-models", json=body)
    _check(r)
    assert r.status_code in (404, 422), r.text


@pytest.mark.parametrize(
    "body",
    [
        {"name": "d", "format": "csv", "content": "run,duration_s\n1,2"},
        {"name": "d", "format": "csv", "content": "\x00"},
        {"name": "d", "format": "json", "content": "{}"},
        {"name": "d", "format": "json", "content": '{"runs": [1]}'},
        {
            "name": "d",
            "format": "json",
            "content": '{"runs": [{"I": "x", "V": [], "T": [], "duration_s": 1}]}',
        },
        {"name": "d", "format": "xml", "content": "<a/>"},
        {"name": "d", "format": "json", "content": "[" * 5000},
        {"name": "d", "format": "json", "content": True},
    ],
)
def test_dataset_imports(client, body):
    r = client.post("/api/v1/datasets", json=body)
    _check(r)
    assert r.status_code == 422, r.text


def test_the_battery_is_large_enough():
    n = (
        len(JOB_FIELDS) * len(NASTY_VALUES)
        + 3 * len(TASK_MUTATIONS)
        + len(RAW_BODIES) * len(RAW_ENDPOINTS)
        + len(PATHS)
        + 16
    )
    assert n >= 200, n
