"""The Dask fleet (server/jobs/fleet.py): jobs per minute with 1 and 2 workers, and how many paced simulated
cells one server and N workers hold.

    PYTHONPATH=. .venv/bin/python benchmarks/fleet.py [--quick] [--write]

A scheduler (LocalCluster, no workers of its own), ``dask worker`` processes (no nanny) and the service
(``python -m server``, THERMOPT_EXECUTOR=dask) each in their own process, all on this machine.

* Throughput: ``JOBS`` optimisation jobs of the built-in ``simple`` task (``CYCLES`` cycles each, no
  pacing, seeds 0..), all queued at once, with 1 then 2 workers of one thread; THERMOPT_MAX_WORKERS =
  the worker count. Jobs per minute = JOBS / wall time from the first POST to the last success.
* Capacity: 2 workers of ``THREADS`` threads; M jobs at once with ``pace_s`` = PACE (a simulated cell
  whose cycle lasts PACE s, as a real cell's takes its cycle time) for WINDOW s; the cycles recorded per
  second against the M / PACE the cells ask for. A cell is held while its cycles keep their pace. These
  jobs start from the nominal settings (``model_start`` false): the model-based start costs ~12 s of CPU
  in the first three cycles, which would make the start-up, not the steady state, the measurement.
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
from _common import machine, replace_section

ROOT = Path(__file__).resolve().parents[1]
JOBS, CYCLES = 8, 12
THREADS, PACE, WINDOW = 64, 2.0, 30.0
CAPACITY_M = (8, 16, 24, 32)


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (/proc/PID/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Fleet:
    """A scheduler, ``workers`` dask workers of ``threads`` threads, and the service, in ``tmp``."""

    def __init__(self, tmp: Path, workers: int, threads: int, max_jobs: int) -> None:
        import distributed

        self.tmp = tmp
        self.cluster = distributed.LocalCluster(n_workers=0, processes=True, dashboard_address=None)
        env = os.environ | {"PYTHONPATH": str(ROOT)}
        self.procs = [
            subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", self.cluster.scheduler_address]
                + ["--no-nanny", "--nthreads", str(threads), "--no-dashboard", "--local-directory", str(tmp)],
                env=env,
                cwd=tmp,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            for _ in range(workers)
        ]
        with distributed.Client(self.cluster.scheduler_address) as c:
            c.wait_for_workers(workers, timeout=120)
        self.port = _port()
        self.server = subprocess.Popen(
            [sys.executable, "-m", "server"],
            env=env
            | {
                "THERMOPT_DATA_DIR": str(tmp / "data"),
                "THERMOPT_PORT": str(self.port),
                "THERMOPT_VIEWER_ENABLED": "false",
                "THERMOPT_LOG_LEVEL": "warning",
                "THERMOPT_EXECUTOR": "dask",
                "THERMOPT_EXECUTOR_ADDRESS": self.cluster.scheduler_address,
                "THERMOPT_MAX_WORKERS": str(max_jobs),
            },
            cwd=tmp,
            stdout=(tmp / "server.log").open("ab"),
            stderr=subprocess.STDOUT,
        )
        self.http = httpx.Client(base_url=f"http://127.0.0.1:{self.port}", timeout=60)
        deadline = time.monotonic() + 120
        while True:
            try:
                if self.http.get("/api/v1/health").status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"service not up: {(tmp / 'server.log').read_text()[-2000:]}")
            time.sleep(0.2)

    def post(self, seed: int, cycles: int, pace_s: float = 0.0, model_start: bool = True) -> int:
        body = {"kind": "optimisation", "task_id": 1, "max_cycles": cycles, "seed": seed, "pace_s": pace_s}
        body["model_start"] = model_start
        r = self.http.post("/api/v1/jobs", json=body)
        r.raise_for_status()
        return r.json()["id"]

    def jobs(self, ids: list[int]) -> list[dict]:
        return [self.http.get(f"/api/v1/jobs/{i}").json() for i in ids]

    def close(self) -> None:
        self.http.close()
        self.server.terminate()
        try:
            self.server.wait(30)
        except subprocess.TimeoutExpired:
            self.server.kill()
        for p in self.procs:
            p.kill()
            p.wait(10)
        self.cluster.close()


def throughput(workers: int, jobs: int, cycles: int) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="thermopt-fleet-bench-"))
    fleet = Fleet(tmp, workers, 1, workers)
    try:
        t0 = time.monotonic()
        ids = [fleet.post(seed, cycles) for seed in range(jobs)]
        while True:
            states = [j["status"] for j in fleet.jobs(ids)]
            if all(s in {"succeeded", "failed", "cancelled", "interrupted"} for s in states):
                break
            time.sleep(0.2)
        wall = time.monotonic() - t0
        assert states == ["succeeded"] * jobs, states
        worker_cpu = sum(_cpu_s(p.pid) for p in fleet.procs)  # fresh processes: all of it this run
        load = os.getloadavg()[0]
    finally:
        fleet.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return {
        "workers": workers,
        "wall_s": wall,
        "jobs_per_min": jobs / wall * 60,
        "cores": worker_cpu / wall,  # how many cores the workers obtained on this shared machine
        "cpu_per_job_s": worker_cpu / jobs,
        "load": load,
    }


def capacity(m: int, workers: int = 2) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="thermopt-fleet-bench-"))
    fleet = Fleet(tmp, workers, THREADS, m)
    try:
        ids = [fleet.post(seed, 5000, PACE, model_start=False) for seed in range(m)]
        deadline = time.monotonic() + 120
        while sum(j["status"] == "running" and j["cycles"] >= 2 for j in fleet.jobs(ids)) < m:
            if time.monotonic() > deadline:
                raise RuntimeError("the jobs did not all start")
            time.sleep(0.5)
        c0, t0 = sum(j["cycles"] for j in fleet.jobs(ids)), time.monotonic()
        srv0, wrk0 = _cpu_s(fleet.server.pid), sum(_cpu_s(p.pid) for p in fleet.procs)
        lat = []
        while time.monotonic() - t0 < WINDOW:
            s = time.perf_counter()
            fleet.http.get("/api/v1/health")
            lat.append(time.perf_counter() - s)
            time.sleep(0.5)
        c1, t1 = sum(j["cycles"] for j in fleet.jobs(ids)), time.monotonic()
        srv1, wrk1 = _cpu_s(fleet.server.pid), sum(_cpu_s(p.pid) for p in fleet.procs)
        for i in ids:
            fleet.http.post(f"/api/v1/jobs/{i}/cancel")
    finally:
        fleet.close()
        shutil.rmtree(tmp, ignore_errors=True)
    rate, asked = (c1 - c0) / (t1 - t0), m / PACE
    lat.sort()
    n = max(c1 - c0, 1)
    return {
        "cells": m,
        "cycles_per_s": rate,
        "asked": asked,
        "kept": rate / asked,
        "health_p50": lat[len(lat) // 2],
        "server_ms": 1000 * (srv1 - srv0) / n,  # the service's CPU per recorded cycle
        "worker_ms": 1000 * (wrk1 - wrk0) / n,  # the workers' CPU per cycle
    }


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer jobs and cells (a smoke run)")
    ap.add_argument("--write", action="store_true", help="write the section of BENCHMARKS.md")
    args = ap.parse_args()
    jobs, cells = (3, (4,)) if args.quick else (JOBS, CAPACITY_M)
    rows = [throughput(n, jobs, CYCLES) for n in (1, 2)]
    for r in rows:
        print(
            f"throughput: {r['workers']} worker(s): {r['jobs_per_min']:.1f} jobs/min ({r['wall_s']:.1f} s), "
            f"workers got {r['cores']:.2f} cores, {r['cpu_per_job_s']:.1f} CPU s/job, load {r['load']:.1f}",
            flush=True,
        )
    caps = []
    for m in cells:
        caps.append(capacity(m))
        c = caps[-1]
        print(
            f"capacity: {m} cells: {c['cycles_per_s']:.2f} cycles/s of {c['asked']:.2f} asked "
            f"({100 * c['kept']:.0f} %), health p50 {1000 * c['health_p50']:.0f} ms, CPU per cycle: "
            f"service {c['server_ms']:.0f} ms, workers {c['worker_ms']:.0f} ms",
            flush=True,
        )
    if args.write:
        lines = [
            "## Dask fleet: jobs per minute and cells held (issue 18)",
            "",
            f"`PYTHONPATH=. .venv/bin/python benchmarks/fleet.py --write`, {machine()}; scheduler, workers"
            " (`dask worker --no-nanny`) and service on this one machine, shared with other work.",
            "",
            f"Throughput: {jobs} jobs of `simple`, {CYCLES} cycles each, unpaced, queued at once;"
            " workers of one thread; THERMOPT_MAX_WORKERS = workers.",
            "",
            "| Dask workers | wall time | jobs per minute | cores the workers got | workers' CPU per job"
            " | load average (1 min) at the end |",
            "|---|---|---|---|---|---|",
            *[
                f"| {r['workers']} | {r['wall_s']:.1f} s | {r['jobs_per_min']:.1f} | {r['cores']:.2f} |"
                f" {r['cpu_per_job_s']:.1f} s | {r['load']:.1f} |"
                for r in rows
            ],
            "",
            f"Capacity: 2 workers of {THREADS} threads, M jobs of `simple` at once with `pace_s` = {PACE} s"
            f" (a cell whose cycle lasts {PACE} s), `model_start` false (steady-state cycles of ~0.1-0.2 s"
            f" CPU, not the model-based start's ~12 s), cycles recorded over {WINDOW:.0f} s once every job"
            " ran two:",
            "",
            "| cells (jobs) | cycles/s recorded | cycles/s asked | pace kept | GET /health p50"
            " | service CPU / cycle | workers' CPU / cycle |",
            "|---|---|---|---|---|---|---|",
            *[
                f"| {c['cells']} | {c['cycles_per_s']:.2f} | {c['asked']:.2f} | {100 * c['kept']:.0f} % |"
                f" {1000 * c['health_p50']:.0f} ms | {c['server_ms']:.0f} ms | {c['worker_ms']:.0f} ms |"
                for c in caps
            ],
            "",
        ]
        replace_section(lines[0], "\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
