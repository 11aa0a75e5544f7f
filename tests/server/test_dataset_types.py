"""A JSON dataset's values are read strictly (issue 14): ``"21600"`` is not 21600, ``true`` is not 1,
NaN is no reading. Each is a 422 naming the value's place, ``body.content.runs[3].duration_s``."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient

from thermopt_core.thermal.experiments import ExperimentSettings, run_experiments


@pytest.fixture(scope="module")
def campaign():
    return run_experiments(ExperimentSettings(n_runs=13, seed=4)).dataset


def _post(client: TestClient, content: str, fmt: str = "json"):
    return client.post("/api/v1/datasets", json={"name": "typed", "format": fmt, "content": content})


def _problem(r, field: str) -> str:
    assert r.status_code == 422, r.text
    body = r.json()
    assert r.headers["content-type"].startswith("application/problem+json")
    fields = [e["field"] for e in body["errors"]]
    assert fields == [field], body
    assert body["detail"].startswith(field + ": "), body
    return body["errors"][0]["message"]


@pytest.mark.parametrize(
    ("run", "key", "value", "words"),
    [
        (3, "duration_s", "21600", "a string ('21600')"),
        (0, "t_amb_c", True, "a boolean (true)"),
        (5, "t_amb_c", None, "null"),
        (2, "run", "3", "a string ('3')"),
        (1, "duration_s", [21600.0], "a list"),
    ],
)
def test_a_scalar_that_is_not_a_number_is_named(client, campaign, run, key, value, words):
    doc = campaign.to_dict()
    doc["runs"][run][key] = value
    message = _problem(_post(client, json.dumps(doc)), f"body.content.runs[{run}].{key}")
    assert message == f"expected a number, got {words}"


@pytest.mark.parametrize(
    ("key", "j", "value", "words"),
    [("T", 2, "48.1", "a string ('48.1')"), ("I", 0, False, "a boolean (false)"), ("V", 5, {}, "an object")],
)
def test_a_list_element_that_is_not_a_number_is_named(client, campaign, key, j, value, words):
    doc = campaign.to_dict()
    doc["runs"][4][key][j] = value
    message = _problem(_post(client, json.dumps(doc)), f"body.content.runs[4].{key}[{j}]")
    assert message == f"expected a number, got {words}"


@pytest.mark.parametrize(
    ("literal", "words"), [("NaN", "NaN"), ("Infinity", "infinite"), ("-Infinity", "infinite")]
)
def test_a_non_finite_number_is_named(client, campaign, literal, words):
    doc = campaign.to_dict()
    doc["runs"][3]["duration_s"] = "@@"
    text = json.dumps(doc).replace('"@@"', literal)  # json.loads reads these literals as floats
    message = _problem(_post(client, text), "body.content.runs[3].duration_s")
    assert message == f"expected a finite number, got {words}"


def test_an_integer_no_float_holds_is_named_not_a_500(client, campaign):
    doc = campaign.to_dict()
    doc["runs"][0]["duration_s"] = "@@"
    message = _problem(
        _post(client, json.dumps(doc).replace('"@@"', "9" * 400)), "body.content.runs[0].duration_s"
    )
    assert "400 digits" in message


def test_a_vector_that_is_not_a_list_and_wrong_names_are_named(client, campaign):
    doc = campaign.to_dict()
    doc["runs"][7]["T"] = "48.1"
    assert "a list of numbers" in _problem(_post(client, json.dumps(doc)), "body.content.runs[7].T")
    doc = campaign.to_dict()
    doc["point_names"] = ["winding", 2]
    assert (
        _problem(_post(client, json.dumps(doc)), "body.content.point_names[1]")
        == "expected a string, got a number (2)"
    )
    doc = campaign.to_dict()
    doc["point_names"] = "winding"
    _problem(_post(client, json.dumps(doc)), "body.content.point_names")
    doc = campaign.to_dict()
    doc["metadata"] = [1]
    _problem(_post(client, json.dumps(doc)), "body.content.metadata")


def test_a_key_given_twice_in_a_run_is_named(client, campaign):
    doc = campaign.to_dict()
    text = json.dumps(doc).replace('"run": 1, ', '"run": 1, "t_amb_c": 20.0, ', 1)
    message = _problem(_post(client, text), "body.content.runs[0].t_amb_c")
    assert "appears twice" in message


def test_the_exported_json_and_the_csv_still_import_alike(client, campaign):
    """The strict reading changes nothing for a well-formed file, integers included."""
    doc = campaign.to_dict()
    doc["runs"][0]["duration_s"] = 21600  # an integer is a number
    as_json = _post(client, json.dumps(doc))
    as_csv = _post(client, campaign.to_csv(), "csv")
    assert as_json.status_code == as_csv.status_code == 201, (as_json.text, as_csv.text)
    assert (as_json.json()["runs"], as_json.json()["points"]) == (
        as_csv.json()["runs"],
        as_csv.json()["points"],
    )
    stored = client.get(f"/api/v1/datasets/{as_json.json()['id']}").json()["data"]
    assert stored["runs"][0]["duration_s"] == 21600.0


def test_csv_messages_are_unchanged(client, campaign):
    lines = campaign.to_csv().splitlines()
    cells = lines[4].split(",")
    cells[1] = "abc"
    lines[4] = ",".join(cells)
    r = _post(client, "\n".join(lines), "csv")
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "body.content", r.text
    assert "duration_s is not a number" in r.json()["detail"]
