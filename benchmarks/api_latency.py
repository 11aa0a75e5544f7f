"""GET latency of the REST API for 20 concurrent clients while 2 optimisation jobs run (issue 7).

Target: with 2 optimisation jobs running, p99 latency of the GET endpoints for 20 concurrent clients
under 50 ms. The script starts the real server (``python -m server``, its own temporary data
directory, THERMOPT_MAX_WORKERS=2), starts two optimisation jobs (tasks 2 = pick_and_place and
5 = load_unload, bang-zero-bang, 2000 cycles, no pacing) and keeps both running for the whole
measurement: a job that stops early (stagnation) is replaced by the same job with the next seed.
Then 20 asyncio clients (one ``httpx.AsyncClient`` and one keep-alive connection each) loop over a
mix of GET endpoints without pause; after a warm-up every request's latency is recorded (request
sent to body read). The same again with a pause after each response (``--think-ms``, 250 ms ± 50 %
by default, the clients spread out), then both with the jobs cancelled (0 jobs).

The clients run on the same machine as the server and its job workers: on 2 cores they compete
with them, and their own event loop's delays are part of the figures (reported: loop lag, CPU).

    .venv/bin/python benchmarks/api_latency.py            # 5 s warm-up + 30 s, 4 phases (~3 min)
    .venv/bin/python benchmarks/api_latency.py --quick    # 2 s + 8 s per phase
    .venv/bin/python benchmarks/api_latency.py --write    # and update its section of BENCHMARKS.md
"""

from __future__ import annotations

import argparse
import asyncio
import datetime as dt
import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path

import httpx
import numpy as np
from _common import machine, replace_section

ROOT = Path(__file__).resolve().parents[1]
SECTION = "## Service: GET latency under load (issue 7)"
TARGET_P99_MS = 50.0
TERMINAL = {"succeeded", "failed", "cancelled", "interrupted"}
API = "/api/v1"

# (name in the table, path template); {job} is one of the two jobs, alternating.
ENDPOINTS = [
    ("health", f"{API}/health"),
    ("jobs", f"{API}/jobs"),
    ("jobs/{id}", f"{API}/jobs/{{job}}"),
    ("jobs/{id}/history?limit=100", f"{API}/jobs/{{job}}/history?limit=100"),
    ("tasks", f"{API}/tasks"),
    ("thermal-models", f"{API}/thermal-models"),
    ("thermal-models/1", f"{API}/thermal-models/1"),
    ("robots", f"{API}/robots"),
]


def job_body(task_id: int, seed: int, model_start: bool) -> dict:
    body = {"kind": "optimisation", "task_id": task_id, "method": "bzb", "max_cycles": 2000, "pace_s": 0}
    if not model_start:
        # The model-based start evaluates the model for ~60 s on load_unload before its second
        # cycle: without it, cycles (and their database writes) go on from the first second.
        body["model_start"] = False
    return body | {"seed": seed}


# --------------------------------------------------------------------------- the server


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``python -m server`` in a subprocess on a free port with its own data directory."""

    def __init__(self, data_dir: Path, max_workers: int) -> None:
        self.data_dir = data_dir
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = data_dir.parent / "server.log"
        self.max_workers = max_workers
        self.proc: subprocess.Popen | None = None

    def start(self, timeout_s: float = 60.0) -> Server:
        env = os.environ | {
            "THERMOPT_DATA_DIR": str(self.data_dir),
            "THERMOPT_PORT": str(self.port),
            "THERMOPT_VIEWER_ENABLED": "false",
            "THERMOPT_LOG_LEVEL": "warning",
            "THERMOPT_MAX_WORKERS": str(self.max_workers),
        }
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "server"],
            cwd=ROOT,
            env=env,
            stdout=self.log.open("ab"),
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                tail = self.log.read_text()[-2000:]
                raise RuntimeError(f"server exited with {self.proc.returncode}: {tail}")
            try:
                if httpx.get(f"{self.url}{API}/health", timeout=1.0).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise RuntimeError(f"server not up after {timeout_s} s: {self.log.read_text()[-2000:]}")

    def stop(self) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)  # its own session: the server and its workers
            self.proc.wait(5)


def _stat(pid: int) -> list[str] | None:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def cpu_seconds(server_pid: int) -> dict[str, float]:
    """CPU seconds (user + system, Linux /proc) of the server process and of its children (the job
    workers): the live ones plus those it has reaped, so a replaced worker still counts."""
    tick = os.sysconf("SC_CLK_TCK")
    own = _stat(server_pid)
    if own is None:
        return {}
    out = {
        "server": (int(own[11]) + int(own[12])) / tick,
        "job workers": (int(own[13]) + int(own[14])) / tick,
    }
    for entry in os.listdir("/proc"):
        st = _stat(int(entry)) if entry.isdigit() else None
        if st is not None and int(st[1]) == server_pid:
            out["job workers"] += sum(int(x) for x in st[11:15]) / tick
    return out


def renice(pid: int, nice: int) -> None:
    """Set the nice value of every thread of ``pid`` (on Linux it is per thread; new ones inherit it)."""
    try:
        tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return
    for tid in tids:
        try:
            if os.getpriority(os.PRIO_PROCESS, tid) != nice:
                os.setpriority(os.PRIO_PROCESS, tid, nice)
        except OSError:
            pass


# --------------------------------------------------------------------------- the jobs


@dataclass
class Slot:
    """One of the optimisation jobs kept running: its task, and the jobs it went through."""

    task_id: int
    seed: int = 0
    job_ids: list[int] = field(default_factory=list)
    status: str = "queued"
    cycles: int = 0
    worker_pid: int | None = None
    samples: list[tuple[float, int, int, str]] = field(default_factory=list)  # (time, job, cycles, status)

    @property
    def job_id(self) -> int:
        return self.job_ids[-1]


class JobKeeper:
    """Starts the jobs and, while ``keep`` is set, replaces any that ends by the same job, next seed."""

    def __init__(
        self, client: httpx.AsyncClient, task_ids: list[int], model_start: bool, nice: int | None = None
    ) -> None:
        self.client = client
        self.slots = [Slot(t) for t in task_ids]
        self.model_start = model_start
        self.nice = nice
        self.keep = True
        self.replacements: list[tuple[float, int, int]] = []  # (time, old job, new job)

    async def _create(self, slot: Slot) -> None:
        r = await self.client.post(f"{API}/jobs", json=job_body(slot.task_id, slot.seed, self.model_start))
        if r.status_code != 202:
            raise RuntimeError(f"POST /jobs for task {slot.task_id}: {r.status_code} {r.text}")
        slot.job_ids.append(r.json()["id"])
        slot.status, slot.cycles = "queued", 0

    async def start(self) -> None:
        for slot in self.slots:
            await self._create(slot)

    async def poll(self) -> None:
        for slot in self.slots:
            job = (await self.client.get(f"{API}/jobs/{slot.job_id}")).json()
            slot.status, slot.cycles, slot.worker_pid = job["status"], job["cycles"], job.get("worker_pid")
            slot.samples.append((time.monotonic(), slot.job_id, slot.cycles, slot.status))
            if self.nice is not None and slot.worker_pid:
                renice(slot.worker_pid, self.nice)
            if slot.status in TERMINAL and self.keep:
                old = slot.job_id
                slot.seed += 1
                await self._create(slot)
                self.replacements.append((time.monotonic(), old, slot.job_id))

    async def run(self, stop: asyncio.Event, period_s: float = 0.5) -> None:
        while not stop.is_set():
            await self.poll()
            try:
                await asyncio.wait_for(stop.wait(), period_s)
            except TimeoutError:
                pass

    async def wait_cycling(self, timeout_s: float = 120.0) -> None:
        """Until every slot's job is running and has written a cycle."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            await self.poll()
            if all(s.status == "running" and s.cycles > 0 for s in self.slots):
                return
            await asyncio.sleep(0.5)
        state = [(s.job_id, s.status) for s in self.slots]
        raise RuntimeError(f"jobs not cycling after {timeout_s} s: {state}")

    async def cancel_all(self, timeout_s: float = 60.0) -> None:
        self.keep = False
        for slot in self.slots:
            await self.client.post(f"{API}/jobs/{slot.job_id}/cancel")
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            await self.poll()
            if all(s.status in TERMINAL for s in self.slots):
                return
            await asyncio.sleep(0.5)
        raise RuntimeError("jobs did not stop after cancel")

    def window(self, slot: Slot, t0: float, t1: float) -> dict:
        """Cycles run in [t0, t1] (over the slot's jobs), and how often a job was seen running."""
        inside = [s for s in slot.samples if t0 <= s[0] <= t1]
        pts = [s for s in slot.samples if s[0] < t0][-1:] + inside
        cycles = 0
        for (_, j0, c0, _), (_, j1, c1, _) in zip(pts, pts[1:], strict=False):
            cycles += c1 - c0 if j1 == j0 else c1
        statuses = [s[3] for s in inside]
        return {
            "task_id": slot.task_id,
            "cycles": cycles,
            "rate": cycles / (t1 - t0),
            "running": sum(st == "running" for st in statuses) / max(len(statuses), 1),
            "jobs": sorted({s[1] for s in pts}),
        }


# --------------------------------------------------------------------------- the clients


@dataclass
class Sample:
    endpoint: int
    start: float
    latency_s: float
    status: int
    nbytes: int


async def client_loop(
    k: int,
    base_url: str,
    job_ids: Callable[[], list[int]],
    t_end: float,
    out: list[Sample],
    think_s: float,
) -> None:
    limits = httpx.Limits(max_connections=1, max_keepalive_connections=1)
    rng = random.Random(k)
    async with httpx.AsyncClient(base_url=base_url, timeout=30.0, limits=limits) as client:
        if think_s:  # spread the clients out: no bursts of 20 requests at once
            await asyncio.sleep(rng.uniform(0, think_s))
        i = k  # each client starts at another endpoint of the mix
        while time.monotonic() < t_end:
            e = i % len(ENDPOINTS)
            ids = job_ids()
            path = ENDPOINTS[e][1].format(job=ids[(i // len(ENDPOINTS)) % len(ids)])
            t0 = time.monotonic()
            try:
                r = await client.get(path)
                status, nbytes = r.status_code, len(r.content)
            except httpx.HTTPError:
                status, nbytes = 0, 0
            out.append(Sample(e, t0, time.monotonic() - t0, status, nbytes))
            i += 1
            if think_s:
                await asyncio.sleep(think_s * rng.uniform(0.5, 1.5))


async def loop_lag(t_end: float, out: list[float], period_s: float = 0.005) -> None:
    """How late the clients' own event loop wakes up (its share of every latency)."""
    while time.monotonic() < t_end:
        t0 = time.monotonic()
        await asyncio.sleep(period_s)
        out.append(time.monotonic() - t0 - period_s)


@dataclass
class Phase:
    samples: list[Sample]
    duration_s: float
    lag_s: list[float]
    cpu: dict[str, float]  # process → CPU seconds in the window / window
    loadavg: tuple[float, float, float]
    jobs: list[dict] = field(default_factory=list)


async def measure(
    base_url: str,
    job_ids: Callable[[], list[int]],
    clients: int,
    warmup_s: float,
    duration_s: float,
    think_s: float,
    server_pid: int,
    keeper: JobKeeper | None,
) -> Phase:
    loadavg = os.getloadavg()
    samples: list[Sample] = []
    lag: list[float] = []
    t_measure = time.monotonic() + warmup_s
    t_end = t_measure + duration_s
    stop = asyncio.Event()
    keeper_task = asyncio.create_task(keeper.run(stop)) if keeper is not None else None
    tasks = [
        asyncio.create_task(client_loop(k, base_url, job_ids, t_end, samples, think_s))
        for k in range(clients)
    ]
    await asyncio.sleep(max(0.0, t_measure - time.monotonic()))
    cpu0 = cpu_seconds(server_pid)
    client0 = time.process_time()
    lag_task = asyncio.create_task(loop_lag(t_end, lag))
    await asyncio.gather(*tasks, lag_task)
    elapsed = time.monotonic() - t_measure
    cpu = {name: (c1 - cpu0[name]) / elapsed for name, c1 in cpu_seconds(server_pid).items() if name in cpu0}
    if keeper is None:
        cpu.pop("job workers", None)
    cpu["clients"] = (time.process_time() - client0) / elapsed
    jobs = []
    if keeper is not None:
        stop.set()
        await keeper_task
        jobs = [keeper.window(s, t_measure, t_end) for s in keeper.slots]
    kept = [s for s in samples if t_measure <= s.start < t_end]
    return Phase(kept, duration_s, lag, cpu, loadavg, jobs)


# --------------------------------------------------------------------------- figures


def stats(samples: list[Sample]) -> dict:
    if not samples:
        return {"n": 0, "p50": np.nan, "p95": np.nan, "p99": np.nan, "max": np.nan, "errors": 0, "kb": np.nan}
    lat = np.array([s.latency_s for s in samples]) * 1e3
    p50, p95, p99 = np.percentile(lat, [50, 95, 99])
    return {
        "n": len(samples),
        "p50": p50,
        "p95": p95,
        "p99": p99,
        "max": lat.max(),
        "errors": sum(s.status != 200 for s in samples),
        "kb": np.mean([s.nbytes for s in samples]) / 1024,
    }


def _ms(x: float) -> str:
    return f"{x:.1f}" if x < 100 else f"{x:.0f}"


def _cpu_line(p: Phase) -> str:
    return ", ".join(f"{k} {v * 100:.0f}" for k, v in p.cpu.items())


def _lag(p: Phase) -> str:
    if not p.lag_s:
        return "–"
    p50, p99 = np.percentile(np.array(p.lag_s) * 1e3, [50, 99])
    return f"{p50:.1f} / {p99:.1f}"


def _jobs_line(p: Phase) -> str:
    return "; ".join(
        f"task {j['task_id']} (job {', '.join(map(str, j['jobs']))}): {j['cycles']} cycles, "
        f"**{j['rate']:.1f} cycles/s**, running at {j['running'] * 100:.0f} % of the polls"
        for j in p.jobs
    )


def render(phases: dict[tuple[str, str], Phase], meta: dict) -> str:
    """The BENCHMARKS.md section; ``phases[(load, pacing)]``, load "2 jobs" / "0 jobs"."""
    loaded, idle = phases[("2 jobs", "closed")], phases[("0 jobs", "closed")]

    def row(name: str, a: dict, b: dict, bold: bool = False) -> str:
        ratio = a["p99"] / b["p99"] if b["n"] and b["p99"] > 0 else float("nan")
        cells = [name, f"{a['kb']:.1f}", str(a["n"]), _ms(a["p50"]), _ms(a["p95"])]
        cells += [f"**{_ms(a['p99'])}**" if bold else _ms(a["p99"]), _ms(a["max"]), str(a["errors"])]
        cells += [str(b["n"]), _ms(b["p50"]), _ms(b["p95"]), _ms(b["p99"]), _ms(b["max"]), str(b["errors"])]
        cells.append(f"{ratio:.1f}×")
        return "| " + " | ".join(cells) + " |"

    over_a, over_b = stats(loaded.samples), stats(idle.samples)
    met = over_a["p99"] < TARGET_P99_MS and over_a["errors"] == 0
    body = json.dumps(job_body(0, 0, meta["model_start"])).replace('"task_id": 0', '"task_id": 2 | 5')
    body = body.replace(', "seed": 0', "")
    nice = "" if meta["nice"] is None else f" **Experiment: job workers reniced to {meta['nice']}.**"
    loads = ", ".join(f"{load} {pacing} {p.loadavg[0]:.2f}" for (load, pacing), p in phases.items())
    out = [
        SECTION,
        f"Command: `{meta['command']}` ({meta['warmup_s']:g} s warm-up + {meta['duration_s']:g} s "
        f"measured per phase; total wall time {meta['wall_s'] / 60:.1f} min).",
        f"Machine: {meta['machine']} ({meta['date']}); commit {meta['commit']}; "
        f"httpx {meta['httpx']}, uvicorn {meta['uvicorn']}, FastAPI {meta['fastapi']}. "
        f"Load average (1 min) before each phase: {loads} (a shared machine: other sessions' "
        f"processes ran too).{nice}",
        "",
        f"The real server (`python -m server`, THERMOPT_MAX_WORKERS=2, a temporary data directory) and "
        f"{meta['clients']} concurrent clients: asyncio tasks in one process, one `httpx.AsyncClient` "
        f"(one keep-alive connection) each, looping without pause over the {len(ENDPOINTS)} GET "
        "endpoints below in turn (each client from another one); `{id}` alternates between the two "
        "jobs. Latency = request sent to body read; any status other than 200 is an error. **The clients "
        "run on the same 2-core machine as the server and its 2 job workers.** 2 jobs: "
        f"`POST /api/v1/jobs {body}` (tasks 2 = pick_and_place, 5 = load_unload; without the "
        "model-based start, which would keep load_unload at cycle 1 for ~60 s), each checked running "
        "with its `cycles` growing through the window; a job that stops early (stagnation) is replaced "
        "by the same job with the next seed. 0 jobs: the same server right after cancelling them (the "
        "same stored jobs). KB: mean response body with 2 jobs.",
        "",
        "| endpoint | KB | 2 jobs: requests | p50 (ms) | p95 (ms) | p99 (ms) | max (ms) | errors "
        "| 0 jobs: requests | p50 (ms) | p95 (ms) | p99 (ms) | max (ms) | errors | p99 2 jobs / 0 jobs |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for e, (name, _) in enumerate(ENDPOINTS):
        a = stats([s for s in loaded.samples if s.endpoint == e])
        b = stats([s for s in idle.samples if s.endpoint == e])
        out.append(row(f"`{name}`", a, b))
    out.append(row("**all**", over_a, over_b, bold=True))
    out += [
        "",
        f"Jobs during the 2-job window: {_jobs_line(loaded)}; {meta['replacements']} replacement "
        "job(s) over the run.",
        "",
        "| clients | load | requests/s | p50 (ms) | p95 (ms) | p99 (ms) | max (ms) | errors "
        "| CPU in the window, % of one core (job workers: both) | server CPU per request (ms) "
        "| clients' loop lag p50 / p99 (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (load, pacing), p in phases.items():
        st = stats(p.samples)
        how = (
            "no pause"
            if pacing == "closed"
            else f"pause of {meta['think_s'] * 1e3:g} ms ± 50 % after each response"
        )
        out.append(
            f"| {meta['clients']}, {how} | {load} | {st['n'] / p.duration_s:.0f} | {_ms(st['p50'])} "
            f"| {_ms(st['p95'])} | {_ms(st['p99'])} | {_ms(st['max'])} | {st['errors']} | {_cpu_line(p)} "
            f"| {p.cpu.get('server', np.nan) * p.duration_s / max(st['n'], 1) * 1e3:.1f} | {_lag(p)} |"
        )
    paced = phases.get(("2 jobs", "paced"))
    target = f"Target: p99 under {TARGET_P99_MS:g} ms overall with 2 jobs running (20 clients, no pause) — "
    target += (
        f"**met** ({_ms(over_a['p99'])} ms)."
        if met
        else f"**not met** ({_ms(over_a['p99'])} ms, {over_a['errors']} errors)."
    )
    if paced is not None:
        p99 = _ms(stats(paced.samples)["p99"])
        target += f" With a {meta['think_s'] * 1e3:g} ms pause per client: p99 {p99} ms."
    out += [
        "",
        "Server CPU per request: the server process's CPU time in the window over the clients' requests "
        "(the job keeper's ~4 requests/s are in the CPU time too). Clients' loop lag: how late the "
        "clients' own event loop wakes from 5 ms sleeps, an upper bound of the clients' share of a latency.",
        "",
        target,
    ]
    return "\n".join(out) + "\n"


def update_benchmarks_md(section: str) -> None:
    replace_section(SECTION, section, ROOT / "BENCHMARKS.md")


def commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        )
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return out.stdout.strip()


# --------------------------------------------------------------------------- main


async def run(args: argparse.Namespace, server: Server) -> tuple[dict[tuple[str, str], Phase], JobKeeper]:
    phases: dict[tuple[str, str], Phase] = {}
    pacings = [("closed", 0.0)] + ([] if args.think_ms <= 0 else [("paced", args.think_ms / 1e3)])
    async with httpx.AsyncClient(base_url=server.url, timeout=30.0) as control:
        keeper = JobKeeper(control, [2, 5], model_start=args.model_start, nice=args.renice_workers)
        await keeper.start()
        await keeper.wait_cycling()

        def running_ids() -> list[int]:
            return [s.job_id for s in keeper.slots]

        for load in ("2 jobs", "0 jobs"):
            job_ids = running_ids
            if load == "0 jobs":
                await keeper.cancel_all()
                job_ids = (lambda ids: lambda: ids)(running_ids())
            for pacing, think_s in pacings:
                print(f"measuring: {load}, {pacing} (jobs {job_ids()})", flush=True)
                p = await measure(
                    server.url,
                    job_ids,
                    args.clients,
                    args.warmup,
                    args.duration,
                    think_s,
                    server.proc.pid,
                    keeper if load == "2 jobs" else None,
                )
                st = stats(p.samples)
                print(
                    f"  {st['n']} requests, p50 {st['p50']:.1f} ms, p99 {st['p99']:.1f} ms, "
                    f"{st['errors']} errors; CPU {_cpu_line(p)}; {_jobs_line(p)}",
                    flush=True,
                )
                phases[(load, pacing)] = p
    return phases, keeper


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="2 s warm-up + 8 s per phase")
    ap.add_argument("--write", action="store_true", help="update the section of BENCHMARKS.md")
    ap.add_argument("--clients", type=int, default=20)
    ap.add_argument("--warmup", type=float, default=None, help="s before recording (default 5, quick 2)")
    ap.add_argument("--duration", type=float, default=None, help="s recorded per phase (default 30, quick 8)")
    ap.add_argument(
        "--think-ms",
        type=float,
        default=250.0,
        help="also measure with this pause after each response (default 250; 0: skip)",
    )
    ap.add_argument(
        "--renice-workers",
        type=int,
        default=None,
        metavar="N",
        help="experiment: set the job workers' nice value to N (what a worker-side os.nice would give)",
    )
    ap.add_argument(
        "--model-start",
        action="store_true",
        help="keep the jobs' model-based start (load_unload then writes no cycle for ~60 s)",
    )
    args = ap.parse_args()
    args.warmup = args.warmup if args.warmup is not None else (2.0 if args.quick else 5.0)
    args.duration = args.duration if args.duration is not None else (8.0 if args.quick else 30.0)
    t0 = time.monotonic()
    tmp = Path(tempfile.mkdtemp(prefix="thermopt-latency-"))
    server = Server(tmp / "data", max_workers=2)
    print(f"machine: {machine()}", flush=True)
    try:
        server.start()
        phases, keeper = asyncio.run(run(args, server))
    finally:
        server.stop()
        shutil.rmtree(tmp, ignore_errors=True)
    meta = {
        "command": " ".join([".venv/bin/python benchmarks/api_latency.py", *sys.argv[1:]]),
        "machine": machine(),
        "date": dt.date.today().isoformat(),
        "commit": commit(),
        "clients": args.clients,
        "warmup_s": args.warmup,
        "duration_s": args.duration,
        "think_s": args.think_ms / 1e3,
        "nice": args.renice_workers,
        "httpx": httpx.__version__,
        "uvicorn": version("uvicorn"),
        "fastapi": version("fastapi"),
        "model_start": args.model_start,
        "replacements": len(keeper.replacements),
        "wall_s": time.monotonic() - t0,
    }
    text = render(phases, meta)
    print()
    print(text)
    bad = [j for p in phases.values() for j in p.jobs if j["cycles"] <= 0 or j["running"] < 0.5]
    if bad:
        print(f"WARNING: jobs not running through the measurement: {bad}", file=sys.stderr)
    if args.write:
        if args.quick:
            print("--quick figures are not written to BENCHMARKS.md", file=sys.stderr)
        else:
            update_benchmarks_md(text)
            print("BENCHMARKS.md updated")
    return 0


if __name__ == "__main__":
    sys.exit(main())
