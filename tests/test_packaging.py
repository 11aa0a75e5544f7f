"""Packaging: the wheel holds every package and the dashboard; installed alone it serves (as in Docker)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import httpx
import pytest
from setuptools import find_packages

ROOT = Path(__file__).resolve().parents[1]


def test_listed_packages_are_the_packages_in_the_tree():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = set(find_packages(where=str(ROOT), include=["thermopt_core*", "server*"]))
    assert listed - {"thermopt_web"} == found


@pytest.mark.e2e
def test_built_wheel_installs_in_a_fresh_venv_and_serves(tmp_path):
    """What the Dockerfile does: pip wheel, install into a clean environment, run ``thermopt serve``."""
    wheels = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", str(ROOT), "-w", str(wheels)],
        check=True,
        timeout=600,
    )
    (wheel,) = wheels.glob("thermopt-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    subprocess.run([venv / "bin" / "pip", "install", "-q", str(wheel)], check=True, timeout=1800)
    sock_port = _free_port()
    workdir = tmp_path / "run"  # not the checkout: the dashboard must come from the wheel
    workdir.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("THERMOPT_", "PYTHON"))} | {
        "THERMOPT_PORT": str(sock_port),
        "THERMOPT_DATA_DIR": str(tmp_path / "data"),
        "THERMOPT_VIEWER_PORT": "0",
    }
    log = (tmp_path / "serve.log").open("wb")
    proc = subprocess.Popen(
        [venv / "bin" / "thermopt", "serve"], cwd=workdir, env=env, stdout=log, stderr=log
    )
    base = f"http://127.0.0.1:{sock_port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            assert proc.poll() is None, (tmp_path / "serve.log").read_text()[-3000:]
            try:
                health = httpx.get(f"{base}/api/v1/health", timeout=2)
                break
            except httpx.HTTPError:
                assert time.monotonic() < deadline, "no health answer in 120 s"
                time.sleep(0.5)
        assert health.status_code == 200 and health.json()["status"] == "ok"
        index = httpx.get(f"{base}/", timeout=10)
        assert index.status_code == 200 and "<html" in index.text.lower()
        assert httpx.get(f"{base}/vendor/uplot/uPlot.iife.min.js", timeout=10).status_code == 200
        assert "/vendor/swagger-ui/" in httpx.get(f"{base}/docs", timeout=10).text
        assert len(httpx.get(f"{base}/api/v1/tasks", timeout=10).json()) == 5  # seeded from the wheel's data
        # the installed package, not the checkout, is what runs
        out = subprocess.run(
            [venv / "bin" / "python", "-c", "import server, thermopt_web; print(server.__file__)"],
            capture_output=True,
            text=True,
            check=True,
            cwd=workdir,
        )
        assert str(venv) in out.stdout
    finally:
        proc.terminate()
        proc.wait(20)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
