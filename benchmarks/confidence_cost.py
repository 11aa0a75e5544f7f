"""What the confidence costs, stated and measured (issue 14, review 20 M2).

Every finished run states its confidence's cost (``OptimisationResult.confidence_cost``: the
corrected model searched from the answer at the confidence, at the band's centre and at eq. 1's
point estimate). This benchmark measures the same by running each generated thermally bound task
again at confidence 0.5 and 0 on the same cell seed, and compares:

    PYTHONPATH=$PWD .venv/bin/python benchmarks/confidence_cost.py --methods uniform two-level \
        --task-seeds 1 4 5 7 11 --write

Cost = expected cycle at 0.95 / at 0 − 1; band = at 0.95 / at 0.5 − 1 (positive: the confidence
costs time). The rows go to BENCHMARKS.md, "What the confidence costs, stated and measured".
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from _common import machine, replace_section

from thermopt_core.cell import SimulatedCell
from thermopt_core.cell.generate import generate_case
from thermopt_core.optimize.pipeline import make_optimisation, make_problem
from thermopt_core.optimize.results import METHODS, OptimisationConfig
from thermopt_core.robot import default_rx90
from thermopt_core.thermal.defaults import default_thermal_model

HEADING = "## What the confidence costs, stated and measured (issue 14, session 19)"
LEVELS = (0.95, 0.5, 0.0)


def run_case(seed: int, method: str, cycles: int, cell_seed: int) -> dict:
    """One generated thermally bound task at the three confidences, the same cell seed."""
    case = generate_case(seed, bound="thermal")
    thermal = default_thermal_model().with_limits(t_max_c=case.t_max_c)
    row: dict = {"task_seed": seed, "method": method, "t_max_c": case.t_max_c, "motions": 0}
    for level in LEVELS:
        problem = make_problem(method, case.task, default_rx90(), thermal, confidence=level)
        row["motions"] = len(problem.motions)
        cell = SimulatedCell(case.task, thermal_model=thermal, seed=cell_seed)
        t0 = time.perf_counter()
        res = make_optimisation(method, cell, problem, OptimisationConfig(max_cycles=cycles)).run()
        margin = res.true_margin_k
        row[str(level)] = {
            "cycle_s": res.optimized_cycle_time_s,
            "source": res.answer_source,
            "stated": res.confidence_cost,
            "truth_over_k": None if margin is None else -min(margin),
            "wall_s": time.perf_counter() - t0,
        }
    return row


def _pct(v: float | None) -> str:
    return "—" if v is None else f"{100 * v:+.2f} %"


def render(rows: list[dict], command: str) -> str:
    lines = [
        HEADING,
        "",
        f"Command: `{command}` ({machine()}; commit {_commit()}). Generated tasks "
        '`generate_case(seed, bound="thermal")`, cell seed 3, each method\'s run at confidence 0.95 '
        "(stating its cost), then again at 0.5 and 0 on the same cell seed (measuring it). Cost = "
        "expected cycle at 0.95 / at 0 − 1, band = at 0.95 / at 0.5 − 1; the true stabilised T − "
        "T_max of the 0.95 and the 0 answers (simulator) beside.",
        "",
        "| task seed | motions | method | 0.95 answer (s) | cost stated · measured | band stated · measured "
        "| truth − T_max at 0.95 · at 0 |",
        "|---|---|---|---|---|---|---|",
    ]
    diffs, band_diffs = [], []
    for r in rows:
        a, c, z = r["0.95"], r["0.5"], r["0.0"]
        st = a["stated"] or {}
        measured = a["cycle_s"] / z["cycle_s"] - 1
        measured_band = a["cycle_s"] / c["cycle_s"] - 1
        if st.get("cost") is not None:
            diffs.append(st["cost"] - measured)
        if st.get("band_cost") is not None:
            band_diffs.append(st["band_cost"] - measured_band)
        truth = " · ".join(
            "—" if v["truth_over_k"] is None else f"{v['truth_over_k']:+.2f} K" for v in (a, z)
        )
        lines.append(
            f"| {r['task_seed']} | {r['motions']} | {r['method']} | {a['cycle_s']:.3f} | "
            f"{_pct(st.get('cost'))} · {_pct(measured)} | "
            f"{_pct(st.get('band_cost'))} · {_pct(measured_band)} "
            f"| {truth} |"
        )
    if diffs:
        worst = max(diffs, key=abs)
        worst_band = max(band_diffs, key=abs) if band_diffs else None
        lines += [
            "",
            f"Stated − measured, {len(diffs)} runs: cost worst {100 * worst:+.2f} points, median "
            f"{100 * sorted(diffs)[len(diffs) // 2]:+.2f}; band worst "
            f"{'—' if worst_band is None else f'{100 * worst_band:+.2f}'} points. The measured figure is"
            " itself two runs' answers, each within its search's tolerance (the factor search's bracket,"
            " NEWUOA's stagnation), so a point or so either way is the measurement's own resolution.",
        ]
    return "\n".join(lines) + "\n"


def _commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task-seeds", type=int, nargs="+", default=[1, 4, 5, 7, 11])
    ap.add_argument("--methods", nargs="+", choices=METHODS, default=["uniform", "two-level"])
    ap.add_argument("--max-cycles", type=int, default=40)
    ap.add_argument("--cell-seed", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "out" / "confidence_cost.json")
    ap.add_argument("--write", action="store_true", help="write the section of BENCHMARKS.md")
    ap.add_argument("--render-only", action="store_true", help="re-render from --out")
    args = ap.parse_args(argv)
    rows = json.loads(args.out.read_text()) if args.render_only else []
    if rows:  # (the command that made the rows, not this one's defaults)
        args.methods = list(dict.fromkeys(r["method"] for r in rows))
        args.task_seeds = list(dict.fromkeys(r["task_seed"] for r in rows))
    for method in [] if args.render_only else args.methods:
        for seed in args.task_seeds:
            row = run_case(seed, method, args.max_cycles, args.cell_seed)
            rows.append(row)
            a = row["0.95"]
            print(
                json.dumps({k: row[k] for k in ("task_seed", "method")} | {"stated": a["stated"]}), flush=True
            )
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(rows, indent=1))
    command = "PYTHONPATH=$PWD .venv/bin/python benchmarks/confidence_cost.py " + " ".join(
        [
            "--methods",
            *args.methods,
            "--task-seeds",
            *map(str, args.task_seeds),
            "--max-cycles",
            str(args.max_cycles),
        ]
    )
    text = render(rows, command)
    print(text)
    if args.write:
        replace_section(HEADING, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
