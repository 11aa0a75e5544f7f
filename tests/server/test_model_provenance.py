"""An imported model's provenance is bounded (issue 14): a 1 MB one was stored. Its JSON size, depth
and strings have documented limits that what thermopt itself writes fits many times over."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient

from server.schemas.thermal_models import (
    PROVENANCE_MAX_BYTES,
    PROVENANCE_MAX_DEPTH,
    PROVENANCE_MAX_STRING,
)
from thermopt_core.thermal.experiments import ExperimentSettings, run_experiments
from thermopt_core.thermal.identification import identify
from thermopt_core.thermal.transient import attach_transient
from thermopt_core.thermal.transient_defaults import default_transient_model

FIELD = "body.model.provenance"


@pytest.fixture(scope="module")
def identified() -> dict:
    """A model as ``thermopt identify`` writes it (fit_r2, identified_max_c, ...), its transient attached."""
    report = identify(run_experiments(ExperimentSettings(n_runs=13, seed=4)).dataset)
    model = attach_transient(report.model, default_transient_model()).to_dict()
    assert {"fit_r2", "identified_max_c", "method", "transient"} <= set(model["provenance"])
    return model


def _import(client: TestClient, model: dict):
    return client.post("/api/v1/thermal-models", json={"name": "imported", "model": model})


def _refused(r) -> str:
    assert r.status_code == 422, r.text
    body = r.json()
    assert [e["field"] for e in body["errors"]] == [FIELD], body
    assert body["detail"].startswith(FIELD + ": ")
    return body["errors"][0]["message"]


def test_what_identify_writes_fits_with_a_wide_margin(client, identified):
    size = len(json.dumps(identified["provenance"], ensure_ascii=False).encode())
    assert size * 8 < PROVENANCE_MAX_BYTES, size
    r = _import(client, identified)
    assert r.status_code == 201, r.text
    assert r.json()["provenance"]["fit_r2"] == identified["provenance"]["fit_r2"]


def test_an_export_reimports_and_notes_within_the_limits_are_kept(client, identified):
    exported = client.get("/api/v1/thermal-models/1/export").json()
    assert _import(client, exported).status_code == 201
    notes = identified | {
        "provenance": identified["provenance"]
        | {"notes": "x" * PROVENANCE_MAX_STRING, "lab": {"bench": [{"serial": "A-17", "cal": [1, 2]}]}}
    }
    assert _import(client, notes).status_code == 201


def test_a_1_mb_provenance_is_refused(client, identified):
    """Review 16/16b: a 1 MB provenance was stored (201)."""
    before = len(client.get("/api/v1/thermal-models").json())
    big = identified | {"provenance": identified["provenance"] | {"log": ["0123456789"] * 100_000}}
    message = _refused(_import(client, big))
    assert "bytes" in message and str(PROVENANCE_MAX_BYTES) in message
    assert len(client.get("/api/v1/thermal-models").json()) == before  # nothing stored


def test_a_long_string_is_refused_by_its_place(client, identified):
    long = identified | {
        "provenance": identified["provenance"] | {"notes": "x" * (PROVENANCE_MAX_STRING + 1)}
    }
    message = _refused(_import(client, long))
    assert message.startswith("provenance.notes is a string of 2001 characters"), message
    key = identified | {"provenance": {"k" * (PROVENANCE_MAX_STRING + 1): 1}}
    assert "a key of 2001 characters" in _refused(_import(client, key))


def test_deep_nesting_is_refused(client, identified):
    deep: dict = {}
    inner = deep
    for _ in range(PROVENANCE_MAX_DEPTH):  # the provenance itself is level 1
        inner["n"] = {}
        inner = inner["n"]
    message = _refused(_import(client, identified | {"provenance": deep}))
    assert f"more than {PROVENANCE_MAX_DEPTH} levels" in message
    ok: dict = {}
    inner = ok
    for _ in range(PROVENANCE_MAX_DEPTH - 1):
        inner["n"] = {}
        inner = inner["n"]
    assert _import(client, identified | {"provenance": ok}).status_code == 201


def test_a_provenance_that_is_not_an_object_is_still_named(client, identified):
    r = _import(client, identified | {"provenance": ["a"]})
    assert r.status_code == 422 and [e["field"] for e in r.json()["errors"]] == [FIELD], r.text
