"""Helpers of the dashboard's browser tests: the real server as a subprocess, Debian's Chromium.

Used by ``test_dashboard_e2e.py`` and by ``screenshots.py`` (which writes docs/screenshots/).
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
WEB_DIR = REPO / "web"
ARTIFACTS = REPO / "test-artifacts"
VIEWPORT = {"width": 1280, "height": 800}

# Debian's Chromium (apt-get install chromium), never a browser Playwright downloads itself.
CHROMIUM = os.environ.get("THERMOPT_E2E_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    # software WebGL for the viser scene (no GPU on CI)
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
]


def missing_browser_reason() -> str | None:
    """Why the browser tests cannot run here, or None."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed (.venv/bin/pip install playwright; no 'playwright install')"
    if not (Path(CHROMIUM).exists() or shutil.which(CHROMIUM)):
        return f"no Chromium at {CHROMIUM} (apt-get install -y chromium, or set THERMOPT_E2E_CHROMIUM)"
    return None


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Server:
    url: str  # http://127.0.0.1:PORT
    viewer_port: int
    process: subprocess.Popen
    log_path: Path

    def api(self, path: str) -> str:
        return f"{self.url}/api/v1{path}"

    def get_json(self, path: str):
        import json

        with urllib.request.urlopen(self.api(path), timeout=10) as r:
            return json.load(r)

    def post_json(self, path: str, body: dict):
        import json

        req = urllib.request.Request(
            self.api(path), data=json.dumps(body).encode(), headers={"Content-Type": "application/json"}
        )
        with urllib.request.urlopen(req, timeout=30) as r:
            return json.load(r)

    def wait_job(self, job_id: int, statuses: set[str], timeout_s: float = 90.0) -> dict:
        deadline = time.monotonic() + timeout_s
        while True:
            job = self.get_json(f"/jobs/{job_id}")
            if job["status"] in statuses:
                return job
            if time.monotonic() > deadline:
                raise AssertionError(f"job {job_id} still {job['status']} after {timeout_s} s")
            time.sleep(0.3)

    def log_tail(self, n: int = 60) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return "(no server log)"


@contextlib.contextmanager
def running_server(
    data_dir: Path, log_path: Path, extra_env: dict[str, str] | None = None
) -> Iterator[Server]:
    """``python -m server`` on free ports with its data in ``data_dir``; stopped on exit."""
    port, viewer_port = free_port(), free_port()
    inherited = {k: v for k, v in os.environ.items() if not k.startswith("THERMOPT_")}
    env = {
        **inherited,
        "THERMOPT_DATA_DIR": str(data_dir),
        "THERMOPT_HOST": "127.0.0.1",
        "THERMOPT_PORT": str(port),
        "THERMOPT_VIEWER_PORT": str(viewer_port),
        "THERMOPT_WEB_DIR": str(WEB_DIR),
        "THERMOPT_LOG_LEVEL": "warning",
        "PYTHONUNBUFFERED": "1",
        **(extra_env or {}),
    }
    log_path.parent.mkdir(parents=True, exist_ok=True)
    log = open(log_path, "wb")  # noqa: SIM115 - closed below, after the process
    proc = subprocess.Popen(
        [sys.executable, "-m", "server"], cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT
    )
    server = Server(f"http://127.0.0.1:{port}", viewer_port, proc, log_path)
    try:
        deadline = time.monotonic() + 90
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"the server exited with {proc.returncode}:\n{server.log_tail()}")
            try:
                with urllib.request.urlopen(server.api("/health"), timeout=2) as r:
                    if r.status == 200:
                        break
            except (urllib.error.URLError, ConnectionError, TimeoutError):
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"the server did not answer /api/v1/health in 90 s:\n{server.log_tail()}")
            time.sleep(0.25)
        yield server
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
        log.close()


def launch_chromium(playwright):
    return playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)


def image_spread(
    png: bytes, box: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 1.0)
) -> tuple[int, float]:
    """(distinct colours, grey-level standard deviation) of a PNG, cropped to ``box`` (fractions)."""
    from PIL import Image, ImageStat

    img = Image.open(io.BytesIO(png)).convert("RGB")
    w, h = img.size
    crop = img.crop((int(box[0] * w), int(box[1] * h), int(box[2] * w), int(box[3] * h)))
    colours = crop.getcolors(maxcolors=1 << 20)
    distinct = len(colours) if colours is not None else 1 << 20
    return distinct, ImageStat.Stat(crop.convert("L")).stddev[0]
