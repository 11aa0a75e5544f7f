"""/health latency under store faults (issue 16, item 3): target p99 < 100 ms.

Two scenarios against the real server (``python -m server``, its own temporary data directory):

- *reads*: 3 parallel ``GET /datasets/{id}`` of a 300,000-row dataset (44 MB JSON) by curl, /health
  polled every 20 ms from this process for as long as the reads last; repeated ``--repeats`` times
  (the p99 of ~200 polls is its 2nd-largest sample, so one repeat is noisy);
- *freeze*: a 20 s ``fsfreeze`` of a loop-mounted ext4 holding the store while a job writes its
  cycles (root, mkfs.ext4, mount and fsfreeze only; otherwise skipped and said so).

The server and this poller run at nice -10 when root: the figure is the service's latency, not the
scheduler's on a shared machine. ``tests/server/test_store_faults.py`` runs the same scenarios once
as a stall guard (every answer 200, p99 well under a second); the 100 ms target is measured here.

    .venv/bin/python benchmarks/store_faults.py             # 5 repeats of the reads + the freeze (~2 min)
    .venv/bin/python benchmarks/store_faults.py --write     # and update its section of BENCHMARKS.md
"""

from __future__ import annotations

import argparse
import datetime as dt
import gc
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
from _common import machine, replace_section
from api_latency import API, ROOT, Server, commit

sys.path.insert(0, str(ROOT))

SECTION = "## Service: /health under store faults, repeated (issue 16)"
TARGET_P99_MS = 100.0
ROWS = 300_000


def prioritise(pid: int) -> None:
    """The server and this poller ahead of the machine's other load (root only)."""
    if os.geteuid() == 0:
        os.setpriority(os.PRIO_PROCESS, pid, -10)
        os.setpriority(os.PRIO_PROCESS, 0, -10)


def poll_health(url: str, until, min_s: float = 0.0) -> tuple[list[float], int]:
    """/health latencies (s) polled every 20 ms while ``until()`` is false (and at least ``min_s``)."""
    lat, bad = [], 0
    t_min = time.monotonic() + min_s
    with httpx.Client(timeout=5.0) as c:
        while time.monotonic() < t_min or not until():
            t0 = time.perf_counter()
            r = c.get(f"{url}{API}/health")
            lat.append(time.perf_counter() - t0)
            bad += r.status_code != 200
            time.sleep(0.02)
    return lat, bad


def add_big_dataset(data_dir: Path) -> int:
    """A 300,000-row dataset written straight into the server's store; the rows freed before polling
    (a heap of 300,000 dicts would put this process's garbage collector into the figure)."""
    from server.store.database import open_database
    from server.store.datasets import add_dataset

    rng = np.random.default_rng(16)
    runs = [
        {"run": i + 1, "duration_s": 21600.0, "t_amb_c": 25.0, "I": r[:6], "V": r[6:12], "T": r[12:]}
        for i, r in enumerate(np.round(rng.uniform(1, 100, (ROWS, 18)), 3).tolist())
    ]
    db = open_database(data_dir / "thermopt.db")
    try:
        return add_dataset(db, "big", {"schema": "thermopt.thermal_dataset/1", "runs": runs}, ROWS, 6)
    finally:
        db.close()
        del runs
        gc.collect()


def reads(url: str, ds_id: int, out_dir: Path) -> tuple[list[float], int, float]:
    """One repeat: latencies during 3 parallel full reads, non-200 count, and the reads' wall time."""
    outs = [out_dir / f"read-{k}.json" for k in range(3)]
    t0 = time.monotonic()
    readers = [subprocess.Popen(["curl", "-sf", "-o", str(o), f"{url}{API}/datasets/{ds_id}"]) for o in outs]
    lat, bad = poll_health(url, lambda: all(r.poll() is not None for r in readers))
    wall = time.monotonic() - t0
    if any(r.returncode != 0 for r in readers):
        raise RuntimeError(f"a read failed: curl exit codes {[r.returncode for r in readers]}")
    for o in outs:
        o.unlink()
    return lat, bad, wall


def freeze(tmp: Path) -> dict | None:
    """The 20 s freeze scenario, or None when this machine cannot loop-mount and freeze."""
    if os.geteuid() != 0 or not all(shutil.which(t) for t in ("mkfs.ext4", "fsfreeze", "mount")):
        return None
    image, mnt = tmp / "store.img", tmp / "mnt"
    mnt.mkdir()
    subprocess.run(["truncate", "-s", "64M", str(image)], check=True)
    subprocess.run(["mkfs.ext4", "-q", "-F", "-m", "0", str(image)], check=True)
    if subprocess.run(["mount", "-o", "loop", str(image), str(mnt)]).returncode != 0:
        return None
    server = Server(mnt / "data", max_workers=2)
    server.log = tmp / "server-freeze.log"  # not on the disk that freezes
    try:
        server.start()
        prioritise(server.proc.pid)
        httpx.post(
            f"{server.url}{API}/jobs",
            json={"kind": "optimisation", "task_id": 1, "max_cycles": 400, "pace_s": 0.1},
            timeout=10.0,
        )
        time.sleep(2.0)  # the job is writing its cycles
        subprocess.run(["fsfreeze", "-f", str(mnt)], check=True)
        try:
            lat, bad = poll_health(server.url, lambda: True, min_s=20.0)
        finally:
            subprocess.run(["fsfreeze", "-u", str(mnt)], check=True)
        return {"lat": lat, "bad": bad}
    finally:
        server.stop()
        subprocess.run(["umount", "-l", str(mnt)])


def _ms(lat: list[float], q: float) -> float:
    return float(np.percentile(lat, q)) * 1000


def render(rep: list[tuple[list[float], int, float]], frz: dict | None, idle: list[float], meta: dict) -> str:
    pooled = [x for lat, _, _ in rep for x in lat]
    p99s = [_ms(lat, 99) for lat, _, _ in rep]
    out = [
        SECTION,
        f"Machine: {meta['machine']}; load average {meta['load']:.1f} at the start; commit {meta['commit']}; "
        f"{meta['date']}. Server and poller at nice -10 (root: {meta['root']}).",
        "Command: `.venv/bin/python benchmarks/store_faults.py --write` "
        f"({len(rep)} repeats of the reads, {meta['wall_s']:.0f} s). "
        f"Target: /health p99 < {TARGET_P99_MS:.0f} ms.",
        "",
        "| condition | polls | /health p50 | p99 | max | non-200 |",
        "|---|---|---|---|---|---|",
        f"| idle (before the reads) | {len(idle)} | {_ms(idle, 50):.1f} ms | {_ms(idle, 99):.1f} ms | "
        f"{max(idle) * 1000:.1f} ms | 0 |",
        f"| 3 parallel reads of a {ROWS:,}-row dataset (44 MB), {len(rep)} repeats pooled | {len(pooled)} | "
        f"{_ms(pooled, 50):.1f} ms | {_ms(pooled, 99):.1f} ms | {max(pooled) * 1000:.1f} ms | "
        f"{sum(b for _, b, _ in rep)} |",
    ]
    if frz is None:
        out.append("| 20 s fsfreeze of the store | not run: needs root, mkfs.ext4, mount, fsfreeze | | | | |")
    else:
        lat = frz["lat"]
        out.append(
            "| 20 s `fsfreeze` of a loop-mounted ext4 holding the store, a job writing its cycles | "
            f"{len(lat)} | "
            f"{_ms(lat, 50):.1f} ms | {_ms(lat, 99):.1f} ms | {max(lat) * 1000:.1f} ms | {frz['bad']} |"
        )
    out += [
        "",
        "p99 of each repeat of the reads: " + ", ".join(f"{p:.1f}" for p in p99s) + " ms; "
        "the reads took " + ", ".join(f"{w:.1f}" for _, _, w in rep) + " s "
        "(the stream is paced at 256 kiB per 12.5 ms, `STREAM_PAUSE_S`; unpaced, the event loop busy "
        "sending held /health at p99 120–280 ms; before issue 16 a read blocked it for up to 9 s and a "
        "freeze for 15 s).",
        "",
    ]
    return "\n".join(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--write", action="store_true", help="update the section of BENCHMARKS.md")
    args = ap.parse_args()
    t0 = time.monotonic()
    meta = {
        "machine": machine(),
        "load": os.getloadavg()[0],
        "commit": commit(),
        "date": dt.date.today().isoformat(),
        "root": os.geteuid() == 0,
    }
    tmp = Path(tempfile.mkdtemp(prefix="thermopt-store-faults-"))
    server = Server(tmp / "data", max_workers=2)
    try:
        server.start()
        prioritise(server.proc.pid)
        ds_id = add_big_dataset(server.data_dir)
        idle, _ = poll_health(server.url, lambda: True, min_s=3.0)
        rep = []
        for k in range(args.repeats):
            rep.append(reads(server.url, ds_id, tmp))
            print(f"reads {k + 1}: p99 {_ms(rep[-1][0], 99):.1f} ms, {rep[-1][1]} non-200", flush=True)
    finally:
        server.stop()
    frz = freeze(tmp)
    if frz is not None:
        print(f"freeze: p99 {_ms(frz['lat'], 99):.1f} ms, {frz['bad']} non-200", flush=True)
    shutil.rmtree(tmp, ignore_errors=True)
    meta["wall_s"] = time.monotonic() - t0
    section = render(rep, frz, idle, meta)
    print(section)
    if args.write:
        replace_section(SECTION, section, ROOT / "BENCHMARKS.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
