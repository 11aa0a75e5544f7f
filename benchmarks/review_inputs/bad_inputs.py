"""Bad-input probe of `thermopt optimize` (review of issue 14): mutations of hot5.json, each run through the
CLI; prints exit status, whether a traceback appeared, and the last stderr line.

usage: PYTHONPATH=$PWD python benchmarks/review_inputs/bad_inputs.py [OUT_DIR]
(default OUT_DIR: bad/ beside this file)
"""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).parent
BASE = json.loads((HERE / "hot5.json").read_text())


def mutate(f):
    d = copy.deepcopy(BASE)
    f(d)
    return json.dumps(d, allow_nan=True)


def setp(path, value):
    def f(d):
        o = d
        for k in path[:-1]:
            o = o[k]
        o[path[-1]] = value

    return f


def delp(path):
    def f(d):
        o = d
        for k in path[:-1]:
            o = o[k]
        del o[path[-1]]

    return f


CASES = {
    "mass_bool": mutate(setp(["cycle", 0, "mass_kg"], True)),
    "mass_str": mutate(setp(["cycle", 0, "mass_kg"], "4")),
    "mass_nan": mutate(setp(["cycle", 0, "mass_kg"], float("nan"))),
    "mass_inf": mutate(lambda d: None).replace('"mass_kg": 5.0', '"mass_kg": 1e400'),
    "mass_negative": mutate(setp(["cycle", 0, "mass_kg"], -2.0)),
    "mass_1000kg": mutate(setp(["cycle", 0, "mass_kg"], 1000.0)),
    "declared_negative": mutate(setp(["cycle", 0, "declared_mass_kg"], -1.0)),
    "com_negative": mutate(setp(["cycle", 0, "com_offset_m"], -0.3)),
    "com_huge": mutate(setp(["cycle", 0, "com_offset_m"], 50.0)),
    "joint_bool": mutate(setp(["poses", "mid", 3], True)),
    "joint_null": mutate(setp(["poses", "mid", 3], None)),
    "joint_nan": mutate(setp(["poses", "mid", 3], float("nan"))),
    "joint_5_values": mutate(setp(["poses", "mid"], [0.0, -1.1, -0.9, 0.0, -1.1])),
    "joint_out_of_range": mutate(setp(["poses", "low_b", 0], 2.9)),
    "descriptor_str": mutate(setp(["cycle", 1, "descriptor", "accel"], "35")),
    "descriptor_zero": mutate(setp(["cycle", 1, "descriptor", "vel"], 0)),
    "descriptor_301": mutate(setp(["cycle", 1, "descriptor", "accel"], 301)),
    "descriptor_missing_vel": mutate(delp(["cycle", 1, "descriptor", "vel"])),
    "missing_start": mutate(delp(["start"])),
    "missing_cycle": mutate(delp(["cycle"])),
    "missing_target": mutate(delp(["cycle", 1, "target"])),
    "unknown_pose": mutate(setp(["cycle", 1, "target"], "low_c")),
    "plc_missing_std": mutate(delp(["cycle", 5, "std_s"])),
    "plc_negative_mean": mutate(setp(["cycle", 5, "mean_s"], -1.0)),
    "plc_bad_distribution": mutate(setp(["cycle", 5, "distribution"], "poisson")),
    "plc_min_above_mean": mutate(setp(["cycle", 5, "min_s"], 5.0)),
    "kind_unknown": mutate(setp(["cycle", 3, "kind"], "sleep")),
    "cycle_empty": mutate(setp(["cycle"], [])),
    "cycle_not_closed": mutate(delp(["cycle", 4])),
    "top_array": "[1, 2, 3]",
    "empty_file": "",
    "not_json": "name: hot5\ncycle: []\n",
    "truncated": json.dumps(BASE)[:200],
    "latin1": None,  # written as bytes below
    "via_out_of_range": mutate(
        lambda d: (
            d["poses"].update({"far": [2.75, -1.6, -0.5, 0.0, -1.0, 0.0]}),
            d["cycle"][1].update({"via": ["far"]}),
        )
    ),
}


def main() -> None:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else HERE / "bad")
    out.mkdir(exist_ok=True)
    py = sys.executable
    for name, text in CASES.items():
        path = out / f"{name}.json"
        if text is None:
            path.write_bytes(json.dumps(BASE).replace("Fast", "F\xe9st").encode("latin-1"))
        else:
            path.write_text(text)
        p = subprocess.run(
            [
                py,
                "-m",
                "thermopt_core.cli",
                "optimize",
                "--task",
                str(path),
                "--method",
                "uniform",
                "--max-cycles",
                "6",
                "--json",
            ],
            capture_output=True,
            text=True,
            timeout=300,
        )
        err = p.stderr.strip().splitlines()
        tb = "Traceback" in p.stderr
        last = err[-1][:200] if err else ""
        status = ""
        if p.returncode == 0:
            try:
                r = json.loads(p.stdout)
                t = r.get("optimized_cycle_time_s")
                status = f"status={r.get('status')} t={t:.3f} ev={r.get('limit_events')}"
            except Exception as e:  # noqa: BLE001
                status = f"stdout not JSON: {e}"
        print(f"{name:24s} rc={p.returncode} tb={tb} {status} | {last}")


if __name__ == "__main__":
    main()
