"""A job on an external cell: a client process plays the cell over HTTP; it converges like the simulator."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from .conftest import LiveServer, history, wait_for_job

CYCLES = 20


@pytest.mark.parametrize(
    "extra",
    [{}, {"method": "two-level", "t_max_c": 60.0}],
    ids=["bzb", "two-level-tmax"],  # (review 17b: spline resources planned on another T_max)
)
def test_external_cell_job_converges_like_the_simulated_one(live_server: LiveServer, extra):
    with live_server.client() as c:
        common = {"kind": "optimisation", "task_id": 1, "max_cycles": CYCLES, "seed": 3} | extra
        ext = c.post("/api/v1/jobs", json=common | {"cell": "external"}).json()
        assert ext["links"]["next_cycle"].endswith("/cell/next-cycle")
        sim = c.post("/api/v1/jobs", json=common).json()
        # nothing for the simulated job's cell to fetch
        assert c.get(f"/api/v1/jobs/{sim['id']}/cell/next-cycle").status_code == 409
        player = subprocess.run(
            [
                sys.executable,
                "-m",
                "server.cell_client",
                "--url",
                live_server.url,
                "--job",
                str(ext["id"]),
                "--seed",
                "3",
            ],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert player.returncode == 0, player.stderr
        assert f"played {CYCLES} cycles" in player.stdout
        a, b = wait_for_job(c, ext["id"]), wait_for_job(c, sim["id"])
        assert a["status"] == b["status"] == "succeeded"
        ca = [e["data"] for e in history(c, ext["id"], kind="cycle")]
        cb = [e["data"] for e in history(c, sim["id"], kind="cycle")]
        # The same cell, seen through HTTP: the same cycles, the same optimum.
        assert [x["cycle_time_s"] for x in ca] == [x["cycle_time_s"] for x in cb]
        assert [x["x"] for x in ca] == [x["x"] for x in cb]
        assert a["result"]["optimized_cycle_time_s"] == b["result"]["optimized_cycle_time_s"]
        assert a["result"]["true_stabilized_temperature_c"] is None  # a real cell has no truth channel
        # a finished job takes no more measurements
        late = c.post(
            f"/api/v1/jobs/{ext['id']}/cell/measurements",
            json={
                "cycle_index": CYCLES,
                "cycle_time_s": 1.0,
                "t_s": [0, 1],
                "qd_rad_s": [[0] * 6] * 2,
                "torque_nm": [[0] * 6] * 2,
            },
        )
        assert late.status_code == 409


def test_measurements_are_validated(live_server: LiveServer):
    with live_server.client() as c:
        ext = c.post(
            "/api/v1/jobs", json={"kind": "optimisation", "task_id": 1, "max_cycles": 6, "cell": "external"}
        ).json()
        base = f"/api/v1/jobs/{ext['id']}/cell"
        for _ in range(100):
            nxt = c.get(f"{base}/next-cycle")
            if nxt.status_code == 200:
                break
            time.sleep(0.1)
        assert nxt.status_code == 200 and nxt.json()["cycle_index"] == 0
        ok = {
            "cycle_index": 0,
            "cycle_time_s": 1.0,
            "t_s": [0.0, 0.5, 1.0],
            "qd_rad_s": [[0.0] * 6] * 3,
            "torque_nm": [[1.0] * 6] * 3,
        }
        r = c.post(f"{base}/measurements", json=ok | {"torque_nm": [[1.0] * 5] * 3})
        assert r.status_code == 422 and r.json()["errors"][0]["field"] == "body.torque_nm"
        r = c.post(f"{base}/measurements", json=ok | {"t_s": [0.0, 1.0, 0.5]})
        assert r.status_code == 422 and r.json()["errors"][0]["field"] == "body.t_s"
        r = c.post(
            f"{base}/measurements",
            content=json.dumps(ok | {"q_rad": [[float("nan")] * 6] * 3}),
            headers={"content-type": "application/json"},
        )
        assert r.status_code == 422 and r.json()["errors"][0]["field"] == "body.q_rad"

        # simple runs motion, pause, motion, pause; the samples span 0–1 s
        def segs(*spans):
            kinds = ("motion", "pause", "motion", "pause")
            out = []
            for k, (kind, (t0, t1)) in enumerate(zip(kinds, spans, strict=True)):
                out.append(
                    {"kind": kind, "start_s": t0, "end_s": t1}
                    | ({"motion_index": k // 2} if kind == "motion" else {})
                )
            return out

        good = segs((0, 0.4), (0.4, 0.5), (0.5, 0.9), (0.9, 1.0))

        def refused(segments, field="body.segments"):
            r = c.post(f"{base}/measurements", json=ok | {"segments": segments})
            assert r.status_code == 422, r.text
            assert r.json()["errors"][0]["field"].startswith(field), r.json()

        refused([good[0] | {"end_s": -1.0}])  # ends before it starts
        refused([good[0] | {"label": "pick\x00"}, *good[1:]])  # a control character in a label
        refused(good[:1])  # the task's other segments missing
        refused([good[2], good[1], good[0], good[3]])  # out of the task's order
        refused([good[0] | {"end_s": 0.45}, *good[1:]])  # overlaps the pause
        refused([*good[:3], good[3] | {"end_s": 2.0}])  # past the samples
        refused([good[0] | {"start_s": 0.1, "end_s": 0.2}, *good[1:]])  # a motion between samples
        # Values no robot records (review 16: each was stored, one became the job's "answer" at 0.131 s,
        # one failed the job with a pydantic error 19 cycles later)
        for bad, field in (
            ({"cycle_time_s": 3.0}, "body.cycle_time_s"),  # the samples span 1 s
            ({"torque_nm": [[1.0] * 6, [1e30] * 6, [1.0] * 6]}, "body.torque_nm"),
            ({"torque_nm": [[1.0] * 6, [1.0, 4000.0, 1.0, 1.0, 1.0, 1.0], [1.0] * 6]}, "body.torque_nm"),
            ({"torque_nm": [[0.0] * 6] * 3}, "body.torque_nm"),
            ({"qd_rad_s": [[0.0] * 6, [1e6] * 6, [0.0] * 6]}, "body.qd_rad_s"),
            ({"q_rad": [[0.0] * 6, [50.0] * 6, [0.0] * 6]}, "body.q_rad"),
            ({"motion_durations_s": [0.4]}, "body.motion_durations_s"),  # simple has 2 motions
            ({"motion_durations_s": [-0.1, 0.4]}, "body.motion_durations_s"),
        ):
            r = c.post(f"{base}/measurements", json=ok | bad)
            assert r.status_code == 422 and r.json()["errors"][0]["field"] == field, (bad, r.text)
        r = c.post(f"{base}/measurements", json=ok | {"t_s": [100.0, 100.5, 101.0]})
        assert r.status_code == 422 and r.json()["errors"][0]["field"] == "body.t_s"  # not from the start
        r = c.post(f"{base}/measurements", json=ok | {"cycle_index": 7})
        assert r.status_code == 409 and r.json()["errors"][0]["field"] == "body.cycle_index"
        assert c.post(f"{base}/measurements", json=ok | {"segments": good}).status_code == 201
        assert c.post(f"{base}/measurements", json=ok | {"segments": good}).json()["replayed"] is True
        assert c.post(f"{base}/measurements", json=ok | {"cycle_time_s": 2.0}).status_code == 409
        c.post(f"/api/v1/jobs/{ext['id']}/cancel")
        assert wait_for_job(c, ext["id"], timeout_s=30)["status"] == "cancelled"
