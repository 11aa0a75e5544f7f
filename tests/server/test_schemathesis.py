"""Schemathesis over /openapi.json: no operation answers with a server error (slow suite, issue 7).

The real server (``python -m server`` on a free port, a temporary data directory, one job worker)
is fuzzed through its own OpenAPI document (the one it serves at /openapi.json, built at import so
pytest can parametrize over its operations): every operation gets the schema's examples, the
coverage cases (boundary and invalid values) and ``MAX_EXAMPLES`` generated cases (valid and
invalid), derandomized, so every run generates the same requests. A second pass maps the path ids
onto stored resources so its cases get past the 404s. Checks: no 5xx, and every documented
response conforms to its schema. A job the fuzzer creates is cancelled at once, so it never runs a
whole optimisation or identification; the server, its worker and the data directory go at the end
of the module.

The two Server-Sent Events streams never end, so they are not fuzzed; their invalid input is
checked by hand below (a bad ``Last-Event-ID`` is a 422, an unknown job a 404).
"""

from __future__ import annotations

import shutil
import sqlite3
import time
import zlib
from collections.abc import Iterator
from contextlib import closing
from pathlib import Path

import httpx
import pytest

schemathesis = pytest.importorskip("schemathesis")

from hypothesis import HealthCheck, settings  # noqa: E402
from schemathesis.checks import not_a_server_error  # noqa: E402
from schemathesis.specs.openapi.checks import response_schema_conformance  # noqa: E402

from server import Settings, create_app  # noqa: E402
from thermopt_core.thermal.experiments import ExperimentSettings, run_experiments  # noqa: E402

from .conftest import TERMINAL, LiveServer, wait_for_job  # noqa: E402
from .sse import read_events  # noqa: E402

pytestmark = pytest.mark.slow

STREAMS = ["/api/v1/events", "/api/v1/jobs/{job_id}/events"]
MAX_EXAMPLES = 40  # generated cases per operation and test, besides the examples and coverage cases
CHECKS = [not_a_server_error, response_schema_conformance]


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    root = tmp_path_factory.mktemp("schemathesis")
    server = LiveServer(root / "data", env={"THERMOPT_MAX_WORKERS": "1"})
    try:
        _seed_state(server.start())
        yield server
    finally:
        server.stop()
        pids = _worker_pids(server.data_dir / "thermopt.db")
        shutil.rmtree(root, ignore_errors=True)
    alive = [pid for pid in pids if _is_job_worker(pid)]
    assert not alive, f"job workers left running after the server stopped: {alive}"


def _seed_state(server: LiveServer) -> None:
    """Ids the fuzzer's small integers reach: job 1 finished (result, exports, traces), job 2 an
    external-cell job waiting for its first measurement (it holds the only worker), dataset 1."""
    with server.client() as c:
        ds = run_experiments(ExperimentSettings(n_runs=13, seed=3)).dataset
        r = c.post("/api/v1/datasets", json={"name": "fuzz", "format": "csv", "content": ds.to_csv()})
        assert r.status_code == 201, r.text
        body = {"kind": "optimisation", "task_id": 1, "max_cycles": 6, "model_start": False}
        done = wait_for_job(c, c.post("/api/v1/jobs", json=body).json()["id"], timeout_s=120)
        assert done["status"] == "succeeded" and done["id"] == 1, done
        external = c.post("/api/v1/jobs", json=body | {"cell": "external"}).json()["id"]
        deadline = time.monotonic() + 60
        while c.get(f"/api/v1/jobs/{external}/cell/next-cycle").status_code != 200:
            assert time.monotonic() < deadline, "the external-cell job asks for no cycle"
            time.sleep(0.2)


def _worker_pids(db_path: Path) -> list[int]:
    if not db_path.exists():
        return []
    with closing(sqlite3.connect(db_path)) as db:
        return [r[0] for r in db.execute("SELECT worker_pid FROM jobs WHERE worker_pid IS NOT NULL")]


def _is_job_worker(pid: int) -> bool:
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
        status = Path(f"/proc/{pid}/status").read_bytes()
    except OSError:  # gone
        return False
    return b"multiprocessing" in cmdline and b"zombie" not in status


def _openapi() -> dict:
    """The document the server serves at /openapi.json (``test_served_document_is_the_fuzzed_one``).

    Built without starting the app: the schema must exist when pytest collects this module, long
    before the server fixture runs (schemathesis' lazy ``from_fixture`` loader would avoid that, but
    in 4.32.5 it reads ``request.node._nodeid``, which pytest 9 no longer has).
    """
    return create_app(Settings(data_dir=Path("unused"), viewer_enabled=False)).openapi()


schema = schemathesis.openapi.from_dict(_openapi()).exclude(path=STREAMS)


# The same operations with their path ids mapped onto stored resources (``_seed_state``), so the
# cases reach past the 404s: the results, exports, traces, the waiting external-cell job.
EXISTING = {
    "job_id": [1, 2],
    "task_id": [1, 2, 3, 4, 5],
    "thermal_model_id": [1],
    "dataset_id": [1],
    "robot_id": ["rx90"],
    "fmt": ["json", "csv"],
}
existing = schemathesis.openapi.from_dict(_openapi()).exclude(path=STREAMS).include(path_regex=r"\{")


@existing.hook
def map_path_parameters(ctx, path_parameters):
    for name, choices in EXISTING.items():
        if path_parameters and name in path_parameters:
            if name == "job_id" and ctx.operation.path.endswith("/cancel"):
                choices = [1]  # job 2 keeps waiting for its measurement
            path_parameters[name] = choices[zlib.crc32(repr(path_parameters[name]).encode()) % len(choices)]
    return path_parameters


SETTINGS = settings(
    max_examples=MAX_EXAMPLES,
    derandomize=True,
    database=None,
    deadline=None,
    suppress_health_check=list(HealthCheck),
)


def _call(case, live: LiveServer) -> None:
    try:
        response = case.call_and_validate(base_url=live.url, checks=CHECKS, timeout=60)
    except Exception:
        print(f"server log ({live.log}), last lines:\n{live.log.read_text()[-4000:]}")
        raise
    if case.method.upper() == "POST" and case.path == "/api/v1/jobs" and response.status_code == 202:
        # keep the fuzzer's jobs from running whole optimisations: cancel them at once
        httpx.post(f"{live.url}/api/v1/jobs/{response.json()['id']}/cancel", timeout=30)


@schema.parametrize()
@SETTINGS
def test_no_server_error(case, live: LiveServer) -> None:
    _call(case, live)


@existing.parametrize()
@SETTINGS
def test_no_server_error_on_stored_resources(case, live: LiveServer) -> None:
    _call(case, live)


def test_served_document_is_the_fuzzed_one(live: LiveServer) -> None:
    with live.client() as c:
        assert c.get("/openapi.json").json() == _openapi()


# ---------------------------------------------------------------- the streams, by hand


def _status(client: httpx.Client, path: str, **kwargs) -> tuple[int, str, dict]:
    """Status, content type and (for an error) the problem of a GET that may start a stream."""
    with client.stream("GET", path, **kwargs) as r:
        if r.headers.get("content-type", "").startswith("text/event-stream"):
            return r.status_code, r.headers["content-type"], {}
        r.read()
        return r.status_code, r.headers.get("content-type", ""), r.json()


@pytest.fixture(scope="module")
def job_id(live: LiveServer) -> int:
    """The finished job of ``_seed_state``."""
    with live.client() as c:
        assert c.get("/api/v1/jobs/1").json()["status"] in TERMINAL
    return 1


@pytest.mark.parametrize("last_event_id", ["abc", "1.5", "", "0x10"])
def test_streams_refuse_a_bad_last_event_id(live: LiveServer, job_id: int, last_event_id: str) -> None:
    with live.client() as c:
        for path in ("/api/v1/events", f"/api/v1/jobs/{job_id}/events"):
            status, ctype, problem = _status(c, path, headers={"Last-Event-ID": last_event_id})
            assert status == 422, (path, status, problem)
            assert ctype.startswith("application/problem+json")
            assert any(e["field"] == "header.Last-Event-ID" for e in problem["errors"]), problem


def test_streams_refuse_bad_after_and_unknown_jobs(live: LiveServer, job_id: int) -> None:
    with live.client() as c:
        status, _, problem = _status(c, "/api/v1/jobs/999999/events")
        assert status == 404 and any(e["field"] == "job_id" for e in problem["errors"]), problem
        status, _, problem = _status(c, "/api/v1/jobs/999999/events", headers={"Last-Event-ID": "3"})
        assert status == 404, problem
        assert _status(c, "/api/v1/jobs/abc/events")[0] == 422
        assert _status(c, "/api/v1/jobs/-1/events")[0] in (404, 422)  # no such job / not an id
        assert _status(c, f"/api/v1/jobs/{2**63}/events")[0] in (404, 422)  # beyond SQLite's integers
        for path in ("/api/v1/events", f"/api/v1/jobs/{job_id}/events"):
            assert _status(c, path, params={"after": -1})[0] == 422
            assert _status(c, path, params={"after": "x"})[0] == 422


def test_streams_start_with_a_valid_position(live: LiveServer, job_id: int) -> None:
    with live.client() as c:
        # the multiplexed stream never ends: read its opening comment and hang up
        with c.stream("GET", "/api/v1/events", headers={"Last-Event-ID": "0"}) as r:
            assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
            assert next(r.iter_lines()).startswith(":")
        # a finished job's stream replays its log and ends after its final status
        with c.stream("GET", f"/api/v1/jobs/{job_id}/events", headers={"Last-Event-ID": "0"}) as r:
            assert r.status_code == 200
            events = list(read_events(r))
        assert [int(e.id) for e in events] == list(range(1, len(events) + 1))
        assert events[-1].event == "status" and events[-1].json["status"] in TERMINAL


def _stream_outcome(url: str, seconds: float = 3.0, **kwargs) -> int | str:
    """The status of an error, else whether the stream is still "open" after ``seconds`` or "ended"."""
    deadline = time.monotonic() + seconds
    try:
        with httpx.stream("GET", url, timeout=httpx.Timeout(10.0, read=1.0), **kwargs) as r:
            if r.status_code != 200:
                return r.status_code
            for _ in r.iter_bytes():
                if time.monotonic() > deadline:
                    return "open"
            return "ended"
    except httpx.ReadTimeout:
        return "open"


@pytest.mark.parametrize("position", [str(2**63 - 1), str(2**63), str(10**30)])
def test_multiplexed_stream_survives_any_position(live: LiveServer, position: str) -> None:
    """It never ends: a position past the store's integers is refused (422) or streams on."""
    url = f"{live.url}/api/v1/events"
    assert _stream_outcome(url, headers={"Last-Event-ID": position}) in (422, "open")
    assert _stream_outcome(url, params={"after": position}) in (422, "open")


def test_cli_with_every_check(live: LiveServer) -> None:
    """``schemathesis run --checks all`` (the v4 CLI, schemathesis.toml beside pyproject.toml): 0 failures."""
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[2]
    cli = Path(sys.executable).with_name("schemathesis")
    if not cli.exists():
        pytest.skip("the schemathesis command is not installed beside this Python")
    run = subprocess.run(
        [
            str(cli),
            "--config-file",
            str(root / "schemathesis.toml"),
            "run",
            f"{live.url}/openapi.json",
            "--checks",
            "all",
            "-n",
            "10",
            "--generation-deterministic",
            "-w",
            "1",
            *[a for p in STREAMS for a in ("--exclude-path", p)],
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert run.returncode == 0, run.stdout[-6000:]
