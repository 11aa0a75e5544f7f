"""PUT /tasks/{id}: the answer is the request's own write; ETag and If-Match (optimistic concurrency)."""

from __future__ import annotations

import threading

from fastapi.testclient import TestClient

TASK = {
    "name": "axis1",
    "start": [-2.0, 0, 0, 0, 0, 0],
    "cycle": [
        {"kind": "motion", "name": "out", "target": [2.0, 0, 0, 0, 0, 0]},
        {"kind": "motion", "name": "back", "target": [-2.0, 0, 0, 0, 0, 0]},
    ],
}


def _problem(r, status: int, field: str) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    body = r.json()
    assert any(e["field"] == field for e in body["errors"]), body
    return body


def _create(client: TestClient) -> dict:
    r = client.post("/api/v1/tasks", json=TASK)
    assert r.status_code == 201, r.text
    assert r.headers["etag"] == '"1"'
    return r.json()


def _parallel_puts(client: TestClient, task_id: int, n: int, tag: str) -> list[tuple[int, int, str, str]]:
    """``n`` PUTs released together; each answer's (revision, writer, description, ETag)."""
    out: list[tuple[int, int, str, str]] = []
    barrier = threading.Barrier(n)

    def put(i: int) -> None:
        barrier.wait()
        r = client.put(f"/api/v1/tasks/{task_id}", json=TASK | {"description": f"{tag} writer {i}"})
        assert r.status_code == 200, r.text
        body = r.json()
        out.append((body["revision"], i, body["definition"]["description"], r.headers["etag"]))

    threads = [threading.Thread(target=put, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return out


def test_parallel_puts_each_answer_their_own_write(client: TestClient) -> None:
    """review 16 #7 (review/put_race.py): the write and its read-back are one transaction."""
    task_id = _create(client)["id"]
    n, rounds = 12, 3
    for round_ in range(rounds):
        out = _parallel_puts(client, task_id, n, f"round {round_}")
        assert len(out) == n
        for revision, i, description, etag in out:
            assert description == f"round {round_} writer {i}"
            assert etag == f'"{revision}"'
        revisions = sorted(r for r, *_ in out)
        assert revisions == list(range(2 + round_ * n, 2 + (round_ + 1) * n))  # one each, no gap
    final = client.get(f"/api/v1/tasks/{task_id}")
    assert final.json()["revision"] == 1 + rounds * n and final.headers["etag"] == f'"{1 + rounds * n}"'


def test_if_match_makes_a_put_conditional(client: TestClient) -> None:
    task_id = _create(client)["id"]
    url = f"/api/v1/tasks/{task_id}"
    etag = client.get(url).headers["etag"]
    assert etag == '"1"'
    r = client.put(url, json=TASK | {"description": "a"}, headers={"If-Match": etag})
    assert r.status_code == 200 and r.json()["revision"] == 2 and r.headers["etag"] == '"2"'
    # the same (now stale) tag again: 412, naming the current revision, with its ETag
    stale = client.put(url, json=TASK | {"description": "b"}, headers={"If-Match": etag})
    body = _problem(stale, 412, "header.If-Match")
    assert "revision 2" in body["detail"] and 'If-Match: "2"' in body["detail"], body
    assert stale.headers["etag"] == '"2"' and body["title"] == "Precondition Failed"
    assert client.get(url).json()["definition"].get("description") == "a"  # not overwritten
    # a list holding the current tag, and *, both match; a weak tag never does (strong comparison)
    assert client.put(url, json=TASK, headers={"If-Match": '"7", "2"'}).json()["revision"] == 3
    assert client.put(url, json=TASK, headers={"If-Match": "*"}).json()["revision"] == 4
    _problem(client.put(url, json=TASK, headers={"If-Match": 'W/"4"'}), 412, "header.If-Match")
    # no If-Match: the last writer wins, as before
    assert client.put(url, json=TASK | {"description": "c"}).json()["revision"] == 5
    # a header that is not an entity tag is a 422 naming it, not an unconditional write
    for bad in ("5", "", '"5', "abc"):
        _problem(client.put(url, json=TASK, headers={"If-Match": bad}), 422, "header.If-Match")
    assert client.get(url).json()["revision"] == 5


def test_if_match_order_of_answers(client: TestClient) -> None:
    """An unknown id is still a 404, a built-in task still a 409, and a stale tag beats a bad body."""
    _problem(client.put("/api/v1/tasks/999", json=TASK, headers={"If-Match": '"1"'}), 404, "task_id")
    stale = {"If-Match": '"9"'}
    _problem(client.put("/api/v1/tasks/1", json=TASK | {"name": "x"}, headers=stale), 409, "task_id")
    task_id = _create(client)["id"]
    bad = TASK | {"cycle": [{"kind": "motion", "target": "nowhere"}]}
    _problem(client.put(f"/api/v1/tasks/{task_id}", json=bad, headers=stale), 412, "header.If-Match")
    assert client.put(f"/api/v1/tasks/{task_id}", json=bad, headers={"If-Match": '"1"'}).status_code == 422


def test_openapi_documents_etag_and_if_match(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    put = spec["paths"]["/api/v1/tasks/{task_id}"]["put"]
    assert any(p["name"] == "if-match" and p["in"] == "header" for p in put["parameters"])
    assert "412" in put["responses"] and "ETag" in put["responses"]["200"]["headers"]
    assert "ETag" in spec["paths"]["/api/v1/tasks/{task_id}"]["get"]["responses"]["200"]["headers"]


def test_if_match_makes_a_delete_conditional(client: TestClient) -> None:
    """Issue 14: DELETE honours If-Match like PUT (a task changed since it was read is not deleted)."""
    task_id = _create(client)["id"]
    url = f"/api/v1/tasks/{task_id}"
    assert client.put(url, json=TASK | {"description": "changed"}).json()["revision"] == 2
    stale = client.delete(url, headers={"If-Match": '"1"'})
    body = _problem(stale, 412, "header.If-Match")
    assert stale.headers["etag"] == '"2"' and body["title"] == "Precondition Failed"
    message = body["errors"][0]["message"]
    assert message == body["detail"] and message[0].isupper() and message.endswith("."), message
    assert "revision 2" in message and "not deleted" in message and 'If-Match: "2".' in message, message
    _problem(client.delete(url, headers={"If-Match": 'W/"2"'}), 412, "header.If-Match")  # strong comparison
    for bad in ("2", "", '"2', "abc"):  # not an entity tag: a 422 naming it, not an unconditional delete
        _problem(client.delete(url, headers={"If-Match": bad}), 422, "header.If-Match")
    assert client.get(url).status_code == 200  # still there
    assert client.delete(url, headers={"If-Match": '"7", "2"'}).status_code == 204
    assert client.get(url).status_code == 404


def test_delete_without_if_match_or_with_a_star_still_deletes(client: TestClient) -> None:
    first, second = (
        _create(client)["id"],
        client.post("/api/v1/tasks", json=TASK | {"name": "b"}).json()["id"],
    )
    assert client.delete(f"/api/v1/tasks/{first}").status_code == 204
    assert client.delete(f"/api/v1/tasks/{second}", headers={"If-Match": "*"}).status_code == 204
    # an unknown id is still a 404 and a built-in task a 409, whatever the tag
    _problem(client.delete(f"/api/v1/tasks/{first}", headers={"If-Match": '"1"'}), 404, "task_id")
    _problem(client.delete("/api/v1/tasks/1", headers={"If-Match": '"9"'}), 409, "task_id")


def test_openapi_documents_if_match_on_delete(client: TestClient) -> None:
    delete = client.get("/openapi.json").json()["paths"]["/api/v1/tasks/{task_id}"]["delete"]
    assert any(p["name"] == "if-match" and p["in"] == "header" for p in delete["parameters"])
    assert "412" in delete["responses"]
