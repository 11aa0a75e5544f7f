"""The monitor's over-limit alarm on the estimate alone (confidence 0.5) and at 0.95: false alarms on a
cell inside its limit, and the lead before a true crossing.

    PYTHONPATH=. .venv/bin/python benchmarks/monitor_alarms.py [--seeds 1 2 3] [--json FILE]

* **inside**: each built-in task's own settings, T_max per point = the plant's true stabilised
  temperature + ``headroom`` (0.5 / 0.9 / 1.5 K; where an optimised answer sits; at least 1 K over the
  model's floor T_amb + γ), constant 25 °C,
  4 h from cold: every ``stabilized_above_limit`` alarm is false (the truth never passes T_max).
* **ramp**: T_max = truth + 1.5 K, ambient +8 K over 4 h from hour 2, 8 h: when the first alarm
  comes, and how long before the truth passes T_max.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks._common import machine
from thermopt_core.cell import BUILTIN_TASKS, builtin_task
from thermopt_core.cell.ambient import AmbientProfile
from thermopt_core.monitor import MonitorConfig, build_monitor, summarize
from thermopt_core.thermal.defaults import default_thermal_model

CONFIDENCES = (0.5, 0.95)
HEADROOMS_K = (0.5, 0.9, 1.5)


def _truth(task_name: str) -> np.ndarray:
    """(m,) the plant's true stabilised temperature of the task's own cycle (°C, 25 °C ambient)."""
    probe = build_monitor(builtin_task(task_name), config=MonitorConfig(hours=0.02), seed=0)
    probe.step()
    return np.asarray(probe.history.samples[-1].true_stabilized_c)


def _run(task_name, t_max, confidence, seed, hours, ambient=None) -> dict[str, Any]:
    base = default_thermal_model()
    # A point whose truth lies under the model's own floor T_amb + γ (the simple task's J6) cannot
    # bind: its limit goes 1 K above that floor.
    floor = base.t_amb_c + base.gamma + 1.0
    thermal = base.with_limits(t_max_c=np.maximum(t_max, floor).tolist())
    cfg = MonitorConfig(hours=hours, alarm_confidence=confidence)
    mon = build_monitor(builtin_task(task_name), ambient=ambient, config=cfg, seed=seed, thermal=thermal)
    mon.run()
    out = summarize(mon)
    alarms = [a for a in out["alarms"] if a["kind"] == "stabilized_above_limit"]
    first = min((a["t_h"] for a in alarms), default=None)
    cross = out["true_cross_t_h"]
    return {
        "alarms": len(alarms),
        "first_alarm_t_h": first,
        "true_cross_t_h": cross,
        "lead_h": None if first is None or cross is None else cross - first,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    for name in sorted(BUILTIN_TASKS):
        truth = _truth(name)
        for seed in args.seeds:
            for conf in CONFIDENCES:
                for head in HEADROOMS_K:
                    r = _run(name, truth + head, conf, seed, 4.0)
                    rows.append(
                        {
                            "scenario": "inside",
                            "task": name,
                            "seed": seed,
                            "confidence": conf,
                            "headroom_k": head,
                        }
                        | r
                    )
                ramp = AmbientProfile.ramp(25.0, 8.0, 2.0, 4.0)
                r = _run(name, truth + 1.5, conf, seed, 8.0, ramp)
                rows.append(
                    {"scenario": "ramp", "task": name, "seed": seed, "confidence": conf, "headroom_k": 1.5}
                    | r
                )
            print(f"{name} seed {seed} done ({time.perf_counter() - t0:.0f} s)", flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=float))
    print(f"\n{machine()}; {len(rows)} monitor runs, {time.perf_counter() - t0:.0f} s wall\n")
    print(
        "| confidence | inside, headroom 0.5 K: runs with a false alarm (alarms) | 0.9 K | 1.5 K "
        "| ramp: runs alarmed before the crossing | lead, median (min–max) h |"
    )
    print("|---|---|---|---|---|---|")
    for conf in CONFIDENCES:
        cells = []
        for head in HEADROOMS_K:
            sel = [
                r
                for r in rows
                if r["scenario"] == "inside" and r["confidence"] == conf and r["headroom_k"] == head
            ]
            crossed = sum(r["true_cross_t_h"] is not None for r in sel)
            cells.append(
                f"{sum(r['alarms'] > 0 for r in sel)} of {len(sel)} ({sum(r['alarms'] for r in sel)})"
                + (f", truth crossed in {crossed}" if crossed else "")
            )
        ramp = [r for r in rows if r["scenario"] == "ramp" and r["confidence"] == conf]
        leads = [r["lead_h"] for r in ramp if r["lead_h"] is not None]
        early = sum(r["lead_h"] is not None and r["lead_h"] > 0 for r in ramp)
        crossed = sum(r["true_cross_t_h"] is not None for r in ramp)
        lead = f"{np.median(leads):.2f} ({min(leads):.2f}–{max(leads):.2f})" if leads else "–"
        print(f"| {conf:g} | {' | '.join(cells)} | {early} of {crossed} crossing | {lead} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
