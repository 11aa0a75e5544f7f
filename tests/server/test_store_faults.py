"""/health under store faults: a 20 s fsfreeze of the data directory, and 3 parallel reads of a
300,000-row dataset (issue 16, item 3).

These tests guard against a stall: every answer 200 and p99 under ``STALL_P99_S`` (before issue 16 a
read blocked /health for up to 9 s and a freeze for 15 s). The latency target itself (p99 < 100 ms)
is a speed figure, measured by ``benchmarks/store_faults.py`` over repeats and kept in BENCHMARKS.md:
one 3 s poll's p99 is its 2nd-largest sample, and on a shared CI machine that is the scheduler's."""

from __future__ import annotations

import gc
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from .conftest import LiveServer, wait_for_job

pytestmark = pytest.mark.slow


def _prioritise(server: LiveServer) -> None:
    """The server and this poller ahead of the machine's other load (root only): the figure is the
    service's latency, not the scheduler's on a shared 2-core machine (idle p99 ~95 ms at load 8)."""
    if os.geteuid() == 0:
        os.setpriority(os.PRIO_PROCESS, server.proc.pid, -10)
        os.setpriority(os.PRIO_PROCESS, 0, -10)


STALL_P99_S = 0.5  # far above the 100 ms target, far below a blocked event loop or store
IDLE_P99_MAX_S = 0.05  # a machine whose idle /health p99 is above this cannot measure 100 ms


def _require_quiet_machine(url: str) -> None:
    idle, _ = _p99_health(url, 2.0)
    if idle > IDLE_P99_MAX_S:
        load = os.getloadavg()[0]
        pytest.skip(
            f"the machine is too loaded to measure (idle /health p99 {idle * 1000:.0f} ms, load {load:.1f})"
        )


def _p99_health(url: str, seconds: float) -> tuple[float, int]:
    """p99 latency (s) of /health polled for ``seconds``, and how many answers were not 200."""
    lat, bad = [], 0
    deadline = time.monotonic() + seconds
    with httpx.Client(timeout=5.0) as c:
        while time.monotonic() < deadline:
            t0 = time.perf_counter()
            r = c.get(f"{url}/api/v1/health")
            lat.append(time.perf_counter() - t0)
            bad += r.status_code != 200
            time.sleep(0.02)
    return float(np.percentile(lat, 99)), bad


def _loop_ext4(tmp_path: Path) -> Path:  # noqa: D103
    if os.geteuid() != 0 or not all(shutil.which(t) for t in ("mkfs.ext4", "fsfreeze", "mount")):
        pytest.skip("needs root, mkfs.ext4, mount and fsfreeze (a loop-mounted ext4)")
    image, mnt = tmp_path / "store.img", tmp_path / "mnt"
    mnt.mkdir()
    subprocess.run(["truncate", "-s", "64M", str(image)], check=True)
    subprocess.run(["mkfs.ext4", "-q", "-F", "-m", "0", str(image)], check=True)  # no blocks kept for root
    if subprocess.run(["mount", "-o", "loop", str(image), str(mnt)]).returncode != 0:
        pytest.skip("cannot loop-mount here")
    return mnt


def test_health_during_a_20_s_store_freeze(tmp_path):
    mnt = _loop_ext4(tmp_path)
    server = LiveServer(mnt / "data")
    server.log = tmp_path / "server.log"  # not on the disk that freezes
    try:
        server.start()
        _prioritise(server)
        _require_quiet_machine(server.url)
        with server.client() as c:  # a job writing its cycles while the disk freezes
            c.post(
                "/api/v1/jobs", json={"kind": "optimisation", "task_id": 1, "max_cycles": 400, "pace_s": 0.1}
            )
        subprocess.run(["fsfreeze", "-f", str(mnt)], check=True)
        try:
            slow = {}

            def others() -> None:  # the rest of the API answers 503 in bounded time, never hangs
                with httpx.Client(base_url=server.url, timeout=30.0) as c:
                    t0 = time.monotonic()
                    r = c.post("/api/v1/tasks", json={"name": "x"})
                    slow["post"] = (r.status_code, time.monotonic() - t0)

            t = threading.Thread(target=others)
            t.start()
            p99, bad = _p99_health(server.url, 20.0)
            t.join(30)
        finally:
            subprocess.run(["fsfreeze", "-u", str(mnt)], check=True)
        print(f"/health during a 20 s freeze: p99 {p99 * 1000:.1f} ms, {bad} non-200")
        assert p99 < STALL_P99_S, f"/health p99 {p99 * 1000:.1f} ms during the freeze"
        assert bad == 0
        assert slow["post"][0] in (422, 503) and slow["post"][1] < 15, slow
        with server.client() as c:
            assert c.get("/api/v1/health").json()["status"] in ("ok", "degraded")
    finally:
        server.stop()
        subprocess.run(["umount", "-l", str(mnt)])


def test_health_during_three_parallel_reads_of_a_300k_row_dataset(tmp_path):
    from server.store.database import open_database
    from server.store.datasets import add_dataset

    server = LiveServer(tmp_path / "data").start()
    _prioritise(server)
    try:
        _require_quiet_machine(server.url)
        rng = np.random.default_rng(16)
        runs = [
            {"run": i + 1, "duration_s": 21600.0, "t_amb_c": 25.0, "I": r[:6], "V": r[6:12], "T": r[12:]}
            for i, r in enumerate(np.round(rng.uniform(1, 100, (300_000, 18)), 3).tolist())
        ]
        db = open_database(server.data_dir / "thermopt.db")
        try:
            ds_id = add_dataset(db, "big", {"schema": "thermopt.thermal_dataset/1", "runs": runs}, 300_000, 6)
        finally:
            db.close()
        del runs  # 300,000 dicts on this heap would put the poller's garbage collector into the figure
        gc.collect()
        # the readers in their own processes (curl), so this process's poller shares no GIL with them
        out = [tmp_path / f"read-{k}.json" for k in range(3)]
        url = f"{server.url}/api/v1/datasets/{ds_id}"
        readers = [subprocess.Popen(["curl", "-sf", "-o", str(o), url]) for o in out]
        p99, bad = _p99_health(server.url, 3.0)
        assert all(r.wait(120) == 0 for r in readers)
        with httpx.Client(timeout=10.0) as c:
            listed = c.get(f"{server.url}/api/v1/datasets")
        assert listed.status_code == 200 and len(listed.content) < 1000  # the list reads no data
    finally:
        server.stop()
    assert [len(json.loads(o.read_bytes())["data"]["runs"]) for o in out] == [300_000] * 3
    print(f"/health during 3 parallel 300,000-row reads: p99 {p99 * 1000:.1f} ms, {bad} non-200")
    assert p99 < STALL_P99_S and bad == 0, f"/health p99 {p99 * 1000:.1f} ms during the reads"


def test_a_read_only_store_at_start_is_one_line_and_exit_2(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("needs root to mount a read-only file system")
    mnt = tmp_path / "ro"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m,ro", "tmpfs", str(mnt)]).returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        env = os.environ | {"THERMOPT_DATA_DIR": str(mnt / "data"), "THERMOPT_VIEWER_ENABLED": "false"}
        run = subprocess.run(
            [sys.executable, "-m", "thermopt_core.cli", "serve", "--port", "0"],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        subprocess.run(["umount", "-l", str(mnt)])
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "read-only" in lines[0] and "THERMOPT_DATA_DIR" in lines[0], run.stderr


def _big_csv(copies: int) -> str:
    """A valid dataset CSV of ``13 × copies`` runs (~80 bytes a run)."""
    from thermopt_core.thermal.experiments import ExperimentSettings, run_experiments

    lines = run_experiments(ExperimentSettings(n_runs=13, seed=4)).dataset.to_csv().splitlines()
    header = [ln for ln in lines if ln.startswith("#") or ln.startswith("run")]
    rows = [ln for ln in lines if ln and not ln.startswith(("#", "run"))]
    out = [f"{13 * k + i + 1},{r.split(',', 1)[1]}" for k in range(copies) for i, r in enumerate(rows)]
    return "\n".join(header + out) + "\n"


def test_a_full_disk_pauses_the_job_names_the_cause_and_it_resumes(tmp_path):
    """Items 4 and 9: the worker exits naming the full disk, writes answer 507, the runner logs the
    repeating fault a few times only, and once space is freed the job resumes from its checkpoint."""
    from .test_restart import _pid_alive

    mnt = _loop_ext4(tmp_path)
    server = LiveServer(mnt / "data")
    server.log = tmp_path / "server.log"
    filler = mnt / "filler"
    big = {"name": "big", "format": "csv", "content": _big_csv(400)}  # ~0.5 MB
    try:
        server.start()
        _prioritise(server)
        with server.client() as c:
            body = {"kind": "optimisation", "task_id": 1, "max_cycles": 400, "seed": 3, "pace_s": 0.05}
            job_id = c.post("/api/v1/jobs", json=body).json()["id"]
            deadline = time.monotonic() + 90
            while (job := c.get(f"/api/v1/jobs/{job_id}").json())["cycles"] < 3:
                assert time.monotonic() < deadline
                time.sleep(0.1)
            worker = job["worker_pid"]
            subprocess.run(["dd", "if=/dev/zero", f"of={filler}", "bs=1M"], capture_output=True)
            r = c.post("/api/v1/datasets", json=big)
            assert r.status_code == 507, r.text
            assert (
                "disk is full" in r.json()["detail"]
                and r.headers["content-type"] == "application/problem+json"
            )
            deadline = time.monotonic() + 60  # the worker's cycles fill what the WAL had left
            while _pid_alive(worker):
                assert time.monotonic() < deadline, "the worker kept running on a full disk"
                time.sleep(0.2)
            time.sleep(3)  # the runner cannot record the death yet: it retries, logging once
            filler.unlink()
            job = wait_for_job(c, job_id, timeout_s=240)
    finally:
        server.stop()
        subprocess.run(["umount", "-l", str(mnt)])
    assert job["status"] in ("succeeded",), job
    assert job["worker_deaths"] and "disk is full" in job["worker_deaths"][0]["cause"], job["worker_deaths"]
    log = server.log.read_text()
    assert log.count("Traceback") <= 3, log[-3000:]
