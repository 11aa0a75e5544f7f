"""Fixtures of the service tests: an app on a temporary store, and a real server in a subprocess."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from server import Settings, create_app

TERMINAL = {"succeeded", "failed", "cancelled", "interrupted"}


@pytest.fixture(autouse=True)
def _test_client_host(monkeypatch: pytest.MonkeyPatch) -> None:
    """TestClient sends ``Host: testserver``: the tests' apps answer it beside the default names."""
    monkeypatch.setenv("THERMOPT_ALLOWED_HOSTS", "testserver,127.0.0.1,localhost")


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return Settings(data_dir=tmp_path / "data", viewer_enabled=False, max_workers=2)


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings)) as c:
        yield c


def wait_for_job(client, job_id: int, timeout_s: float = 180.0, statuses=TERMINAL) -> dict:
    """Poll until the job reaches one of ``statuses``; its JSON."""
    deadline = time.monotonic() + timeout_s
    while True:
        job = client.get(f"/api/v1/jobs/{job_id}").json()
        if job["status"] in statuses:
            return job
        if time.monotonic() > deadline:
            raise AssertionError(f"job {job_id} still {job['status']} after {timeout_s} s: {job}")
        time.sleep(0.2)


def history(client, job_id: int, kind: str | None = None) -> list[dict]:
    """Every event of a job, page by page."""
    out, after = [], 0
    while True:
        params = {"after": after, "limit": 100} | ({"kind": kind} if kind else {})
        page = client.get(f"/api/v1/jobs/{job_id}/history", params=params).json()
        out += page["items"]
        if not page["items"]:
            return out
        after = page["next_after"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LiveServer:
    """``python -m server`` in a subprocess on a free port with its own data directory."""

    def __init__(self, data_dir: Path, env: dict[str, str] | None = None) -> None:
        self.data_dir = data_dir
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.extra_env = env or {}
        self.proc: subprocess.Popen | None = None
        self.log = data_dir.parent / f"server-{self.port}.log"

    def start(self, timeout_s: float = 60.0) -> LiveServer:
        env = (
            os.environ
            | {
                "THERMOPT_DATA_DIR": str(self.data_dir),
                "THERMOPT_PORT": str(self.port),
                "THERMOPT_VIEWER_ENABLED": "false",
                "THERMOPT_LOG_LEVEL": "warning",
            }
            | self.extra_env
        )
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "server"],
            env=env,
            stdout=self.log.open("ab"),
            stderr=subprocess.STDOUT,
            start_new_session=True,  # kill -9 of the server alone, as a crash would
        )
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(
                    f"server exited with {self.proc.returncode}: {self.log.read_text()[-2000:]}"
                )
            try:
                if httpx.get(f"{self.url}/api/v1/health", timeout=1.0).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise AssertionError(f"server not up after {timeout_s} s: {self.log.read_text()[-2000:]}")

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=30.0)

    def kill9(self) -> None:
        assert self.proc is not None
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


@pytest.fixture
def live_server(tmp_path: Path) -> Iterator[LiveServer]:
    server = LiveServer(tmp_path / "data")
    try:
        yield server.start()
    finally:
        server.stop()
